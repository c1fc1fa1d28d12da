"""Stage configuration: typed dataclasses whose defaults live in `stages/<stage>.toml`.

`load_stage_config(SynthConfig, "synth", cli_overrides)` reads the TOML's `[params]`, applies the
CLI flags that were given (None = not given), builds the dataclass and calls its `validate()`
before any file is opened or worker started.

Every value is type-checked against its field (`check_field_types`: `epochs = "five"` is a
`ConfigError` naming the key and the file), and every `validate()` checks its numbers with
`check_numbers` (finite, and in range, with the parameter's name in the message).
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from collections.abc import Iterable
from pathlib import Path
from typing import Any, Protocol, TypeVar, get_type_hints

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
    where = f"stages/{stage}.toml"
    values = check_field_types(cls, values, where)
    given = {k: v for k, v in (overrides or {}).items() if v is not None}
    values.update(check_field_types(cls, given, f"{stage} options"))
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


def _type_name(hint: Any) -> str:
    if hint is type(None):
        return "None"
    args = typing.get_args(hint)
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        return " or ".join(_type_name(a) for a in args)
    if typing.get_origin(hint) is typing.Literal:
        return " or ".join(repr(a) for a in args)
    return getattr(hint, "__name__", str(hint))


def coerce_value(hint: Any, value: Any) -> tuple[bool, Any]:
    """(ok, value as the field holds it): ints widen to float, lists to tuples, str to Path;
    a bool is never a number and a float never an int."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        for arg in args:
            ok, coerced = coerce_value(arg, value)
            if ok:
                return True, coerced
        return False, value
    if origin is typing.Literal:
        return value in args, value
    if hint is type(None):
        return value is None, value
    if hint is bool:
        return isinstance(value, bool), value
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool), value
    if hint is float:
        ok = isinstance(value, int | float) and not isinstance(value, bool)
        return ok, float(value) if ok else value
    if hint is str:
        return isinstance(value, str), value
    if hint is Path:
        ok = isinstance(value, str | Path)
        return ok, Path(value) if ok else value
    if origin is tuple:
        if not isinstance(value, list | tuple):
            return False, value
        item_hints = args[:1] * len(value) if len(args) == 2 and args[1] is Ellipsis else args
        if len(item_hints) != len(value):
            return False, value
        coerced = [coerce_value(h, v) for h, v in zip(item_hints, value, strict=True)]
        return all(ok for ok, _ in coerced), tuple(v for _, v in coerced)
    return True, value  # nested dataclasses and other types: checked by their own builder


def check_field_types(cls: type, values: dict[str, Any], where: str) -> dict[str, Any]:
    """`values` coerced to the field types of dataclass `cls`; a wrong type is a ConfigError
    naming the key, the value, the expected type and `where` (the file or the flags)."""
    hints = get_type_hints(cls)
    out: dict[str, Any] = {}
    for key, value in values.items():
        hint = hints.get(key)
        if hint is None or dataclasses.is_dataclass(hint):
            out[key] = value
            continue
        ok, coerced = coerce_value(hint, value)
        if not ok:
            raise ConfigError(f"{where}: {key} = {value!r} must be {_type_name(hint)}, "
                              f"not {type(value).__name__}")
        out[key] = coerced
    return out


def check_numbers(config: Any, where: str, *, positive: Iterable[str] = (),
                  non_negative: Iterable[str] = (), fraction: Iterable[str] = ()) -> None:
    """Every int/float field of `config` finite; `positive` > 0, `non_negative` >= 0,
    `fraction` in [0, 1]. The message names the stage and the parameter."""
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        if isinstance(value, float) and not math.isfinite(value):
            raise ConfigError(f"{where}: {f.name} = {value} is not a finite number")
    for name in positive:
        if not getattr(config, name) > 0:
            raise ConfigError(f"{where}: {name} = {getattr(config, name)} must be > 0")
    for name in non_negative:
        if not getattr(config, name) >= 0:
            raise ConfigError(f"{where}: {name} = {getattr(config, name)} must be >= 0")
    for name in fraction:
        if not 0.0 <= getattr(config, name) <= 1.0:
            raise ConfigError(f"{where}: {name} = {getattr(config, name)} must be in [0, 1]")


def toml_value(value: Any) -> str:
    """A TOML literal for a config value (bool, number, string, list of these)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, list | tuple):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    raise ConfigError(f"cannot write {type(value).__name__} to TOML")
