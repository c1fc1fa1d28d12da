from __future__ import annotations

import json
from pathlib import Path

import pytest

from flowdrive_pipeline.errors import DataError
from flowdrive_pipeline.manifest import (
    Manifest,
    is_up_to_date,
    manifest_fingerprint,
    read_manifest,
    stable_hash,
)


def test_stable_hash_ignores_key_order() -> None:
    assert stable_hash({"a": 1, "b": [1, 2]}) == stable_hash({"b": [1, 2], "a": 1})
    assert stable_hash({"a": 1}) != stable_hash({"a": 2})


def test_round_trip_and_up_to_date(tmp_path: Path) -> None:
    manifest = Manifest(stage="fields", params={"sigma": 10.0}, inputs={"cache": "abc"})
    manifest.counts["scenes"] = 3
    manifest.failures["tok"] = "DataError: bad"
    manifest.write(tmp_path)
    back = read_manifest(tmp_path)
    assert back is not None
    assert back.params == {"sigma": 10.0} and back.failures == {"tok": "DataError: bad"}
    assert back.fingerprint == manifest.fingerprint
    assert is_up_to_date(
        tmp_path, Manifest(stage="fields", params={"sigma": 10.0}, inputs={"cache": "abc"})
    )
    # a changed parameter, input or builder version is never taken as up to date
    assert not is_up_to_date(
        tmp_path, Manifest(stage="fields", params={"sigma": 20.0}, inputs={"cache": "abc"})
    )
    assert not is_up_to_date(
        tmp_path, Manifest(stage="fields", params={"sigma": 10.0}, inputs={"cache": "xyz"})
    )
    assert not is_up_to_date(
        tmp_path,
        Manifest(
            stage="fields", params={"sigma": 10.0}, inputs={"cache": "abc"}, builder_version="2"
        ),
    )
    assert manifest_fingerprint(tmp_path) == manifest.fingerprint


def test_missing_and_corrupt_manifests(tmp_path: Path) -> None:
    assert read_manifest(tmp_path) is None
    with pytest.raises(DataError, match="missing"):
        manifest_fingerprint(tmp_path)
    (tmp_path / "manifest.json").write_text("{not json")
    with pytest.raises(DataError, match="manifest.json: manifest is not valid JSON"):
        read_manifest(tmp_path)
    (tmp_path / "manifest.json").write_text(
        json.dumps({"format_version": 99, "stage": "x", "params": {}})
    )
    with pytest.raises(DataError, match="rerun the stage"):
        read_manifest(tmp_path)
