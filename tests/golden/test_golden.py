"""Golden outputs: a changed field, metric cache or EPDMS with an unchanged version fails here.

Stale artifacts are reused when a definition changes but its version does not (DESIGN.md: never
silently reused). These tests recompute one scene (tests/golden/scene.py) and compare it with the
data saved in tests/golden/ by scripts/regen_golden.py.
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np
import pytest

from tests.golden.scene import (
    EPDMS_FILE,
    FIELDS_FILE,
    METRIC_CACHE_FILE,
    VERSIONS,
    VERSIONS_FILE,
    compute_epdms,
    compute_fields,
    compute_metric_caches,
    metric_cache_arrays,
)

HOW = ("If the change is deliberate: bump {where} (now {version!r}) and run "
       "`.venv/bin/python scripts/regen_golden.py`, then commit the bump with the new "
       "tests/golden/ files. If it is not, the change broke {name}.")  # fmt: skip


def _check_version(name: str) -> None:
    version, where = VERSIONS[name]
    saved = json.loads(VERSIONS_FILE.read_text())[name]
    assert saved == version, (
        f"{where} is {version!r} but tests/golden/ was made with {saved!r}: run "
        "`.venv/bin/python scripts/regen_golden.py` and commit the regenerated files"
    )


def _changed(name: str, what: str) -> str:
    version, where = VERSIONS[name]
    return f"golden {what} changed with {name} version unchanged. " + HOW.format(
        where=where, version=version, name=what
    )


def _compare_arrays(saved: Any, current: dict[str, np.ndarray], name: str, what: str) -> None:
    assert sorted(saved.files) == sorted(current), _changed(name, f"{what} keys")
    for key in saved.files:
        expected, actual = saved[key], current[key]
        if expected.dtype.kind in "fc":
            same = expected.shape == actual.shape and np.allclose(
                actual, expected, rtol=1e-5, atol=1e-6, equal_nan=True
            )
        else:
            same = np.array_equal(actual, expected)
        assert same, _changed(name, f"{what} {key!r}")


def test_fields_match_the_golden_scene() -> None:
    _check_version("fields")
    with np.load(FIELDS_FILE, allow_pickle=False) as saved:
        _compare_arrays(saved, compute_fields(), "fields", "fields")


def test_metric_cache_matches_the_golden_scene() -> None:
    _check_version("metric_cache")
    arrays = {f"{token}/{k}": v for token, cache in compute_metric_caches().items()
              for k, v in metric_cache_arrays(cache).items()}  # fmt: skip
    with np.load(METRIC_CACHE_FILE, allow_pickle=False) as saved:
        _compare_arrays(saved, arrays, "metric_cache", "metric cache")


def test_epdms_matches_the_golden_scene() -> None:
    _check_version("scorer")
    saved = json.loads(EPDMS_FILE.read_text())
    current = compute_epdms()
    assert sorted(current) == sorted(saved), _changed("scorer", "EPDMS proposals")
    for proposal, metrics in saved.items():
        for metric, value in metrics.items():
            assert current[proposal][metric] == pytest.approx(value, abs=1e-9, nan_ok=True), (
                f"{proposal} {metric}: {current[proposal][metric]} != {value}. "
                + _changed("scorer", "EPDMS")
                + " (A metric cache change shows here too: see that test.)"
            )


def test_the_golden_scene_is_not_trivial() -> None:
    """The saved scene exercises every term (so a change to it can show)."""
    saved = json.loads(EPDMS_FILE.read_text())
    for metric in ("nc", "dac", "ddc", "tlc", "ep", "ttc", "lk", "hc", "ec"):
        values = {metrics[metric] for metrics in saved.values()}
        assert min(values) < 1.0 and max(values) == 1.0, metric
    with np.load(FIELDS_FILE) as fields:
        assert fields["u_risk"].max() > 0 and fields["u_lane"].std() > 0
