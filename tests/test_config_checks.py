"""config.py's boundary checks: field types (`epochs = "five"`) and finite, in-range numbers."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from flowdrive_pipeline.cache.stage import CacheConfig
from flowdrive_pipeline.config import check_field_types, check_numbers, load_stage_config
from flowdrive_pipeline.errors import ConfigError
from flowdrive_pipeline.fields.stage import FieldsConfig
from flowdrive_pipeline.metrics.stage import EvaluateConfig
from flowdrive_pipeline.train.config import ExperimentConfig, TrainConfig, load_experiment


@dataclasses.dataclass
class Example:
    count: int = 1
    rate: float = 0.5
    name: str = "a"
    flag: bool = False
    where: Path = Path(".")
    shape: tuple[int, int] = (1, 2)
    widths: tuple[int, ...] = (1,)
    maybe: int | None = None


def test_values_are_coerced_to_their_field_types() -> None:
    got = check_field_types(Example, {"rate": 2, "where": "x", "shape": [3, 4], "widths": [1, 2, 3],
                                      "maybe": None}, "example.toml")
    assert got == {"rate": 2.0, "where": Path("x"), "shape": (3, 4), "widths": (1, 2, 3),
                   "maybe": None}
    assert isinstance(got["rate"], float)


@pytest.mark.parametrize(("key", "value", "message"), [
    ("count", "five", "count = 'five' must be int, not str"),
    ("count", 2.5, "count = 2.5 must be int"),
    ("count", True, "count = True must be int, not bool"),
    ("rate", "fast", "rate = 'fast' must be float"),
    ("flag", 1, "flag = 1 must be bool"),
    ("shape", [1, 2, 3], "shape = [1, 2, 3] must be tuple"),
    ("widths", ["a"], "widths"),
])
def test_a_wrong_type_names_the_key_and_the_file(key: str, value: object, message: str) -> None:
    with pytest.raises(ConfigError, match="example.toml: " + message.replace("[", r"\[")
                       .replace("]", r"\]")):
        check_field_types(Example, {key: value}, "example.toml")


@pytest.mark.parametrize(("cls", "stage", "field", "value"), [
    (FieldsConfig, "fields", "eta", float("nan")), (FieldsConfig, "fields", "eta", float("inf")),
    (FieldsConfig, "fields", "eta", -1.0), (FieldsConfig, "fields", "k_lat", -0.1),
    (FieldsConfig, "fields", "sigma", 0.0), (FieldsConfig, "fields", "x_min", float("-inf")),
    (CacheConfig, "cache", "max_failure_rate", float("nan")),
    (EvaluateConfig, "evaluate", "max_failure_rate", 2.0),
])
def test_every_stage_refuses_non_finite_or_out_of_range_numbers(cls: type, stage: str,
                                                                field: str, value: float) -> None:
    with pytest.raises(ConfigError, match=f"{stage}: {field}"):
        load_stage_config(cls, stage, {field: value})


def test_train_and_model_numbers_are_checked(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="train: lr = nan is not a finite number"):
        dataclasses.replace(TrainConfig(), lr=float("nan")).validate()
    config = tmp_path / "x.toml"
    config.write_text('[model]\nkind = "ego-mlp"\n[loss]\ntraj = -1.0\n')
    with pytest.raises(ConfigError, match="model.loss: traj = -1.0 must be >= 0"):
        load_experiment(config)
    config.write_text('[perception]\nwidths = "wide"\n')
    with pytest.raises(ConfigError, match=r"x.toml \[model\].perception: widths = 'wide'"):
        load_experiment(config)


def test_a_preset_name_resolves_and_an_unknown_one_lists_the_presets() -> None:
    assert isinstance(load_experiment("ego-mlp"), ExperimentConfig)
    with pytest.raises(ConfigError, match="no-such: experiment config not found.*tiny"):
        load_experiment("no-such")


def test_check_numbers_ranges() -> None:
    check_numbers(Example(), "ex", positive=("count",), fraction=("rate",))
    with pytest.raises(ConfigError, match="ex: rate = 1.5 must be in"):
        check_numbers(Example(rate=1.5), "ex", fraction=("rate",))
