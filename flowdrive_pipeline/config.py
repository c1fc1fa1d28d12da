"""Stage configuration: typed dataclasses whose defaults live in `stages/<stage>.toml`.

`load_stage_config(SynthConfig, "synth", cli_overrides)` reads the TOML's `[params]`, applies the
CLI flags that were given (None = not given), builds the dataclass and calls its `validate()`
before any file is opened or worker started.
"""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path
from typing import Any, Protocol, TypeVar

from flowdrive_pipeline.errors import ConfigError
from flowdrive_pipeline.workspace import STAGES_DIR


class StageConfig(Protocol):
    def validate(self) -> None: ...


T = TypeVar("T", bound=StageConfig)


def stage_defaults(stage: str, stages_dir: Path = STAGES_DIR) -> dict[str, Any]:
    """The `[params]` table of `stages/<stage>.toml` (empty when the stage has none)."""
    path = stages_dir / f"{stage}.toml"
    if not path.exists():
        return {}
    try:
        with open(path, "rb") as f:
            return dict(tomllib.load(f).get("params", {}))
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: invalid TOML ({exc})") from exc


def load_stage_config(cls: type[T], stage: str, overrides: dict[str, Any] | None = None) -> T:
    """Defaults from the stage TOML, overridden by the flags that were given, validated."""
    names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    values = stage_defaults(stage)
    unknown = set(values) - names
    if unknown:
        raise ConfigError(f"stages/{stage}.toml: unknown parameters {sorted(unknown)}")
    values.update({k: v for k, v in (overrides or {}).items() if v is not None})
    config = cls(**values)
    config.validate()
    return config


def field_flags(cls: type, flags: dict[str, Any]) -> dict[str, Any]:
    """The command parameters (`locals()`) named like a field of the config dataclass `cls`."""
    names = {f.name for f in dataclasses.fields(cls)}
    return {k: v for k, v in flags.items() if k in names}


def config_from_flags(cls: type[T], stage: str, flags: dict[str, Any]) -> T:
    """`load_stage_config` from a command's parameters (`locals()`): each parameter named like a
    field of `cls` is a flag (None = not given), so a new flag needs no override dict."""
    return load_stage_config(cls, stage, field_flags(cls, flags))


def as_params(config: Any) -> dict[str, Any]:
    """The resolved parameters of a config dataclass, as written into manifests."""
    return {
        k: (str(v) if isinstance(v, Path) else v) for k, v in dataclasses.asdict(config).items()
    }
