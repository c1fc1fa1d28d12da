from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from flowdrive_pipeline.report.stats import (
    METRICS,
    TokenScores,
    load_token_scores,
    mean_ci,
    paired_difference,
    paired_values,
    seed_average,
    summarize,
    unpaired_difference,
)


def scores(tokens: list[str], epdms: np.ndarray, valid: np.ndarray | None = None) -> TokenScores:
    n = len(tokens)
    valid = np.ones(n, bool) if valid is None else valid
    values = {m: np.where(valid, np.asarray(epdms, float), np.nan) for m in METRICS}
    order = np.argsort(tokens)
    return TokenScores(
        np.asarray(tokens)[order], valid[order], {m: v[order] for m, v in values.items()}, "test"
    )


def test_constant_difference_has_a_zero_width_interval_at_that_value() -> None:
    rng = np.random.default_rng(0)
    base = rng.uniform(0.3, 1.0, 200)
    tokens = [f"t{i:03d}" for i in range(200)]
    diff = paired_difference([scores(tokens, base + 0.05)], [scores(tokens, base)])["epdms"]
    assert np.isclose(diff.mean, 0.05) and np.isclose(diff.low, 0.05)
    assert np.isclose(diff.high, 0.05) and not diff.noise and diff.n == 200


def test_random_difference_contains_zero_and_is_labelled_noise() -> None:
    rng = np.random.default_rng(1)
    tokens = [f"t{i}" for i in range(300)]
    a, b = rng.uniform(0, 1, 300), rng.uniform(0, 1, 300)
    diff = paired_difference([scores(tokens, a)], [scores(tokens, b)])["epdms"]
    assert diff.low < 0 < diff.high and diff.noise


def test_pairing_turns_a_small_consistent_gain_into_a_resolved_one() -> None:
    """Scenes vary far more than the methods do: only the paired interval excludes 0."""
    rng = np.random.default_rng(2)
    tokens = [f"t{i}" for i in range(150)]
    scene = rng.uniform(0.0, 1.0, 150)
    a = scene + 0.02 + rng.normal(0, 0.01, 150)
    paired = paired_difference([scores(tokens, a)], [scores(tokens, scene)])["epdms"]
    va, vb = paired_values([scores(tokens, a)], [scores(tokens, scene)], "epdms")
    unpaired = unpaired_difference(va, vb)
    assert paired.low > 0 and not paired.noise
    assert unpaired.noise  # same numbers, pairing ignored: 0 is inside
    assert np.isclose(paired.mean, unpaired.mean)


def test_pairs_by_token_not_by_row_order() -> None:
    a = scores(["x", "y", "z"], np.array([0.9, 0.5, 0.1]))
    b = scores(["z", "x", "y"], np.array([0.0, 0.8, 0.4]))  # same scenes, another order
    diff = paired_difference([a], [b])["epdms"]
    assert np.isclose(diff.mean, 0.1) and np.isclose(diff.low, 0.1) and np.isclose(diff.high, 0.1)


def test_seeds_average_per_scene_on_tokens_valid_in_every_seed() -> None:
    s0 = scores(["a", "b", "c"], np.array([1.0, 0.0, 0.5]), np.array([True, True, False]))
    s1 = scores(["a", "b", "c", "d"], np.array([0.0, 1.0, 0.5, 0.9]))
    averaged = seed_average([s0, s1])
    assert list(averaged.tokens) == ["a", "b", "c"]  # d was not scored by seed 0
    assert np.allclose(averaged.values["epdms"][:2], [0.5, 0.5])
    assert np.isnan(averaged.values["epdms"][2])  # invalid in seed 0: not averaged
    summary = summarize([s0, s1])["epdms"]
    assert summary.n == 2 and np.isclose(summary.mean, 0.5)


def test_mean_interval_contains_the_mean_and_is_reproducible() -> None:
    values = np.random.default_rng(3).normal(0.8, 0.1, 100)
    first, second = mean_ci(values), mean_ci(values)
    assert first == second  # fixed random_state
    assert first.low < first.mean < first.high
    assert np.isnan(mean_ci(np.array([np.nan])).mean)


def test_loads_an_evaluation_parquet_with_nan_ec_and_invalid_rows(tmp_path: Path) -> None:
    columns = {"token": ["b", "a", "c"], "valid": [True, True, False], "reason": ["", "", "x"]}
    for metric in METRICS:
        columns[metric] = [1.0, 0.5, 0.2]
    columns["ec"] = [np.nan, 1.0, 1.0]
    path = tmp_path / "eval.parquet"
    pq.write_table(pa.table(columns), path)
    loaded = load_token_scores(path)
    assert list(loaded.tokens) == ["a", "b", "c"]
    assert np.isclose(loaded.mean("epdms"), 0.75) and loaded.mean("ec") == 1.0


def test_single_seeds_that_disagree_on_the_sign_are_flagged() -> None:
    from flowdrive_pipeline.report.stats import per_seed_differences, seeds_agree

    tokens = [f"t{i}" for i in range(50)]
    base = np.random.default_rng(4).uniform(0.3, 0.9, 50)
    a = [scores(tokens, base + 0.10), scores(tokens, base - 0.02)]
    b = [scores(tokens, base), scores(tokens, base)]
    diffs = per_seed_differences(a, b, "epdms")
    assert np.allclose(diffs, [0.10, -0.02]) and not seeds_agree(diffs)
    assert not paired_difference(a, b)["epdms"].noise  # the scene CI alone would call it real
    assert seeds_agree([0.1, 0.05]) and seeds_agree([])
