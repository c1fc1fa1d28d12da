"""Experiment presets load and validate; the written config.toml reads back identically."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from flowdrive_pipeline.errors import ConfigError
from flowdrive_pipeline.train.config import experiment_from_dict, load_experiment, to_toml
from flowdrive_pipeline.workspace import EXPERIMENTS_DIR

# model presets (other manifests, e.g. report tables, share the folder)
PRESETS = sorted(
    p
    for p in EXPERIMENTS_DIR.glob("*.toml")
    if "[model]" in p.read_text() or "extends" in p.read_text()
)


def test_required_presets_exist() -> None:
    names = {p.stem for p in PRESETS}
    required = {
        "tiny",
        "paper-r34",
        "ego-mlp",
        "transfuser",
        "tiny-no-flow",
        "tiny-fixed-anchors",
        "tiny-no-decoupling",
        "tiny-diffusiondrive",
    }
    assert required <= names


@pytest.mark.parametrize("path", PRESETS, ids=lambda p: p.stem)
def test_preset_round_trips_through_config_toml(path: Path) -> None:
    config = load_experiment(path)
    again = experiment_from_dict(tomllib.loads(to_toml(config.to_dict())))
    assert again == config


def test_ablation_presets_flip_only_their_switch() -> None:
    tiny = load_experiment(EXPERIMENTS_DIR / "tiny.toml")
    no_flow = load_experiment(EXPERIMENTS_DIR / "tiny-no-flow.toml")
    dd = load_experiment(EXPERIMENTS_DIR / "tiny-diffusiondrive.toml")
    assert tiny.model.flow.enabled and not no_flow.model.flow.enabled
    assert no_flow.model.perception == tiny.model.perception
    assert (
        dd.model.flow.enabled,
        dd.model.planner.adaptive_anchors,
        dd.model.planner.motion_decoupling,
    ) == (False, False, False)


def test_overrides_and_unknown_keys(tmp_path: Path) -> None:
    config = load_experiment(EXPERIMENTS_DIR / "tiny.toml", {"epochs": 1, "batch_size": None})
    assert config.train.epochs == 1 and config.train.batch_size == 16
    bad = tmp_path / "bad.toml"
    bad.write_text('extends = "tiny"\n[planner]\nnum_anchor = 3\n')
    (tmp_path / "tiny.toml").write_text((EXPERIMENTS_DIR / "tiny.toml").read_text())
    with pytest.raises(ConfigError, match="num_anchor"):
        load_experiment(bad)


@pytest.mark.parametrize(
    "key,value",
    [("positive", "anchor"), ("heading", "yaw"), ("later_step_base", "noisy"),
     ("selection", "median")],
)
def test_unknown_positive_choice_is_refused(tmp_path: Path, key: str, value: str) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(f'extends = "tiny"\n[planner]\n{key} = "{value}"\n')
    (tmp_path / "tiny.toml").write_text((EXPERIMENTS_DIR / "tiny.toml").read_text())
    with pytest.raises(ConfigError, match=f"planner.{key}"):
        load_experiment(bad)


@pytest.mark.parametrize("weights", ["[1.0, 2.0]", "[1.0, 1.0, 1.0, 0.0, 1.0, 1.0, 1.0]"])
def test_seg_class_weights_need_one_positive_weight_per_class(tmp_path: Path, weights: str
                                                              ) -> None:  # fmt: skip
    bad = tmp_path / "bad.toml"
    bad.write_text(f'extends = "tiny"\n[loss]\nseg_class_weights = {weights}\n')
    (tmp_path / "tiny.toml").write_text((EXPERIMENTS_DIR / "tiny.toml").read_text())
    with pytest.raises(ConfigError, match="seg_class_weights"):
        load_experiment(bad)
