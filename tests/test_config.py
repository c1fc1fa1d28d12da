"""Stage defaults live in stages/<stage>.toml and in the config dataclasses: they must agree, and
every flag's --help must show the TOML default (so a flag added in one place only fails here)."""

from __future__ import annotations

import dataclasses
import typing
from collections.abc import Callable
from typing import Any

import pytest

from flowdrive_pipeline.anchors.command import anchors
from flowdrive_pipeline.anchors.stage import AnchorsConfig
from flowdrive_pipeline.cache.command import cache
from flowdrive_pipeline.cache.stage import CacheConfig
from flowdrive_pipeline.cli_common import _shown
from flowdrive_pipeline.config import stage_defaults
from flowdrive_pipeline.curation.command import curate
from flowdrive_pipeline.curation.stage import CurateConfig
from flowdrive_pipeline.fields.command import fields
from flowdrive_pipeline.fields.stage import FieldsConfig
from flowdrive_pipeline.metrics.command import evaluate, score_vocab
from flowdrive_pipeline.metrics.stage import EvaluateConfig
from flowdrive_pipeline.predict.command import predict
from flowdrive_pipeline.predict.stage import PredictConfig
from flowdrive_pipeline.synth.command import synth
from flowdrive_pipeline.synth.followups import FollowupConfig
from flowdrive_pipeline.synth.followups_command import synth_followups
from flowdrive_pipeline.synth.stage import SynthConfig
from flowdrive_pipeline.train.command import train
from flowdrive_pipeline.train.config import TrainConfig
from flowdrive_pipeline.workspace import STAGES_DIR

# stages/<stage>.toml -> (its config dataclass, the commands whose flags set it)
STAGES: dict[str, tuple[type, tuple[Callable[..., Any], ...]]] = {
    "synth": (SynthConfig, (synth,)),
    "synth-followups": (FollowupConfig, (synth_followups,)),
    "cache": (CacheConfig, (cache,)),
    "anchors": (AnchorsConfig, (anchors,)),
    "fields": (FieldsConfig, (fields,)),
    "train": (TrainConfig, (train,)),
    "predict": (PredictConfig, (predict,)),
    "evaluate": (EvaluateConfig, (evaluate, score_vocab)),
    "curate": (CurateConfig, (curate,)),
}


def test_every_stage_toml_has_a_config() -> None:
    assert sorted(p.stem for p in STAGES_DIR.glob("*.toml")) == sorted(STAGES)


@pytest.mark.parametrize("stage", sorted(STAGES))
def test_toml_defaults_equal_the_dataclass_defaults(stage: str) -> None:
    cls, _ = STAGES[stage]
    defaults = {f.name: f.default for f in dataclasses.fields(cls)}
    toml = stage_defaults(stage)
    assert sorted(toml) == sorted(defaults), f"stages/{stage}.toml and {cls.__name__} fields differ"
    for name, value in toml.items():
        assert value == defaults[name] and type(value) is type(defaults[name]), (
            f"stages/{stage}.toml {name} = {value!r} but {cls.__name__}.{name} = "
            f"{defaults[name]!r}: change both"
        )


@pytest.mark.parametrize("stage", sorted(STAGES))
def test_flags_show_the_toml_default(stage: str) -> None:
    """Every command parameter named like a config field is a `stage_option` of that stage."""
    cls, commands = STAGES[stage]
    names = {f.name for f in dataclasses.fields(cls)}
    toml = stage_defaults(stage)
    for command in commands:
        hints = typing.get_type_hints(command, include_extras=True)
        flags = [p for p in hints if p in names]
        assert flags, f"{command.__name__} exposes no {cls.__name__} field"
        for name in flags:
            info = hints[name].__metadata__[0]
            assert info.help.endswith(f"(default: {_shown(toml[name])})"), (
                f"{command.__name__} --{name}: build it with cli_common.stage_options({stage!r})"
            )
