"""Splits: which logs and scene tokens form navtrain, navtest, ... and where they are defined.

    spec = load_split("navtest", workspace)       # lookup order: split_candidates()
    scenes = load_scenes(workspace, "navtest")     # list[Scene], deterministic order

A split is a flowdrive TOML (below) or a navsim split YAML as navsim ships it (split_yaml.py);
`--split NAME` looks, in order, in the data root's own splits (`splits/<name>.toml`, then
`train_test_split/<name>.yaml`, written by `flowdrive synth`), in navsim's
`$NAVSIM_DEVKIT_ROOT/navsim/planning/script/config/common/train_test_split/<name>.yaml`, then in
the committed `manifests/splits/<name>.toml`; `--split path/to/file.{toml,yaml}` reads one file.

The TOML format (documented in manifests/splits/README.md) mirrors navsim's `scene_filter/*.yaml`:

    [split]
    data_split = "test"          # folder under navsim_logs/ and sensor_blobs/
    logs = ["2021.05...", ...]   # optional; default every log of data_split
    tokens = ["a1b2...", ...]    # optional; default every scene of those logs
    num_history_frames = 4
    num_future_frames = 10
    frame_interval = 1           # or "none": non-overlapping scenes (navsim `null`)
    has_route = true

    [curation]                   # optional: how a curated split was filtered (flowdrive curate)
    source = "navtest_all"       # the uncurated split it filters
    cv_threshold = 0.8           # ... and the thresholds and counts of its rules

A two-stage split (navsim `navhard_two_stage.yaml`) also names the folder of its synthetic
follow-up scenes and navsim's `reactive_all_mapping` (now, prev, [[syn_now, syn_prev], ...]):

    synthetic_scenes = "navhard_two_stage"   # raw/navhard_two_stage/synthetic_scene_pickles/
    reactive_all_mapping = [["<now>", "<prev>", [["<syn_now>", "<syn_prev>"], ...]], ...]
"""

from __future__ import annotations

import json
import os
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, TypeVar

from tqdm import tqdm

from flowdrive_pipeline.atomic import write_text
from flowdrive_pipeline.config import toml_value
from flowdrive_pipeline.errors import DataError
from flowdrive_pipeline.navsim.logs import log_paths, log_scenes
from flowdrive_pipeline.navsim.scene import NUM_FUTURE_FRAMES, NUM_HISTORY_FRAMES, Scene
from flowdrive_pipeline.navsim.split_yaml import (
    TwoStageGroup,
    navsim_split_fields,
    parse_mapping,
    write_navsim_split,
)
from flowdrive_pipeline.workspace import DEVKIT_ROOT_ENV, SPLITS_DIR, Workspace

_KEYS = frozenset({"data_split", "logs", "tokens", "num_history_frames", "num_future_frames",
                   "frame_interval", "has_route", "description", "synthetic_scenes",
                   "reactive_all_mapping", "max_scenes", "synthetic_scene_tokens"})


class _SceneKeys(Protocol):
    """What split filtering reads of a scene: a `Scene` or a `scene_refs.SceneRef`."""

    @property
    def token(self) -> str: ...

    @property
    def final_token(self) -> str: ...


_Keyed = TypeVar("_Keyed", bound=_SceneKeys)

# navsim's own split definitions inside a devkit checkout ($NAVSIM_DEVKIT_ROOT)
NAVSIM_SPLITS_SUBDIR = Path("navsim/planning/script/config/common/train_test_split")
YAML_SUFFIXES = (".yaml", ".yml")
# Reading fewer logs than this shows no bar: it would flash by, and a one-line error after it
# would no longer be one line.
LOG_BAR_MIN_LOGS = 20


@dataclass(frozen=True)
class SplitSpec:
    """A scene filter (navsim `SceneFilter`) plus the data split whose logs it reads."""

    name: str
    data_split: str
    logs: tuple[str, ...] | None = None  # None: all logs of data_split
    tokens: tuple[str, ...] | None = None  # None: all scenes of those logs
    num_history_frames: int = NUM_HISTORY_FRAMES
    num_future_frames: int = NUM_FUTURE_FRAMES
    frame_interval: int | None = 1  # None: non-overlapping (navsim frame_interval null)
    has_route: bool = True
    description: str = ""
    source: Path | None = None  # the TOML it was read from
    # The `[curation]` table of a curated split (source split, thresholds, scenes each rule
    # removed); None for lists not made by `flowdrive curate`.
    curation: dict[str, str | int | float] | None = None

    synthetic_scenes: str | None = None  # folder of synthetic scenes under the data root
    reactive_all_mapping: tuple[TwoStageGroup, ...] | None = None
    # navsim SceneFilter fields beyond the above
    max_scenes: int | None = None  # at most this many stage-1 scenes (in load order)
    include_synthetic_scenes: bool = False  # load synthetic scenes (implied by a mapping)
    synthetic_scene_tokens: tuple[str, ...] | None = None  # only these synthetic scenes
    # stage-2 tokens navsim scores reactively (None: all of the mapping's)
    reactive_synthetic_tokens: tuple[str, ...] | None = None

    @property
    def is_two_stage(self) -> bool:
        return self.reactive_all_mapping is not None

    @property
    def loads_synthetic(self) -> bool:
        return self.include_synthetic_scenes or self.is_two_stage

    @property
    def synthetic_tokens(self) -> tuple[str, ...]:
        """Stage-2 tokens in mapping order (syn_now, syn_prev of each pair)."""
        groups = self.reactive_all_mapping or ()
        return tuple(t for _, _, pairs in groups for pair in pairs for t in pair)

    @property
    def groups(self) -> int:
        return len(self.reactive_all_mapping or ())


def workspace_split_path(workspace: Workspace, name: str) -> Path:
    """`<data root>/splits/<name>.toml`: splits of one dataset (the synth world's)."""
    return workspace.raw / "splits" / f"{name}.toml"


def workspace_yaml_dir(workspace: Workspace) -> Path:
    """`<data root>/train_test_split/`: the same splits as navsim YAMLs, laid out as navsim's
    config folder (copy it into a devkit to run navsim's own scripts on them)."""
    return workspace.raw / "train_test_split"


def navsim_splits_dir() -> Path | None:
    """navsim's `train_test_split/` config folder of $NAVSIM_DEVKIT_ROOT, when set."""
    devkit = os.environ.get(DEVKIT_ROOT_ENV, "").strip()
    return Path(devkit).expanduser() / NAVSIM_SPLITS_SUBDIR if devkit else None


def split_candidates(name: str, workspace: Workspace | None = None) -> list[Path]:
    """Where `--split name` is looked for, in order (module docstring)."""
    candidates = []
    if workspace is not None:
        candidates += [workspace_split_path(workspace, name),
                       workspace_yaml_dir(workspace) / f"{name}.yaml"]  # fmt: skip
    devkit = navsim_splits_dir()
    if devkit is not None:
        candidates.append(devkit / f"{name}.yaml")
    return [*candidates, SPLITS_DIR / f"{name}.toml"]


def split_sources(workspace: Workspace) -> dict[str, Path]:
    """name -> the file `--split name` resolves to (splits.split_candidates' order)."""
    folders = [(workspace.raw / "splits", "*.toml"), (workspace_yaml_dir(workspace), "*.yaml")]
    devkit = navsim_splits_dir()
    if devkit is not None:
        folders.append((devkit, "*.yaml"))
    folders.append((SPLITS_DIR, "*.toml"))
    found: dict[str, Path] = {}
    for folder, pattern in folders:
        for path in sorted(folder.glob(pattern)) if folder.is_dir() else ():
            found.setdefault(path.stem, path)
    return dict(sorted(found.items()))


def split_path(name: str, workspace: Workspace | None = None) -> Path:
    """The file defining split `name` (the first of `split_candidates` that exists)."""
    candidates = split_candidates(name, workspace)
    for path in candidates:
        if path.is_file():
            return path
    looked = ", ".join(map(str, candidates))
    raise DataError(candidates[-1], f"unknown split {name!r} (looked in {looked})")


def _frame_interval(value: object, path: Path) -> int | None:
    if isinstance(value, str) and value.lower() in ("none", "null"):
        return None
    if isinstance(value, int) and not isinstance(value, bool) and value >= 1:
        return value
    raise DataError(path, f"frame_interval must be an integer >= 1 or \"none\", got {value!r}")


def _string_list(table: dict, key: str, path: Path) -> tuple[str, ...] | None:
    value = table.get(key)
    if value is None:
        return None
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise DataError(path, f"{key} must be a list of strings")
    return tuple(value)


def _max_scenes(value: object, path: Path) -> int | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise DataError(path, f"max_scenes must be an integer >= 1, got {value!r}")
    return value


def read_split(path: Path, name: str | None = None) -> SplitSpec:
    """Parse one split file: a navsim YAML (split_yaml.py) or a flowdrive TOML."""
    path = Path(path)
    if path.suffix in YAML_SUFFIXES:
        fields = navsim_split_fields(path)
        return SplitSpec(**{**fields, "name": name or fields["name"]})
    try:
        document = tomllib.loads(path.read_text())
        table = document["split"]
    except (OSError, tomllib.TOMLDecodeError, KeyError) as exc:
        raise DataError(path, f"not a split manifest with a [split] table ({exc!r})") from None
    curation = document.get("curation")
    if curation is not None and not isinstance(curation, dict):
        raise DataError(path, "[curation] must be a table")
    unknown = set(table) - _KEYS
    if unknown or "data_split" not in table:
        raise DataError(path, f"[split] needs data_split; unknown keys {sorted(unknown)}")
    try:
        return SplitSpec(
            name=name or path.stem,
            data_split=str(table["data_split"]),
            logs=_string_list(table, "logs", path),
            tokens=_string_list(table, "tokens", path),
            num_history_frames=int(table.get("num_history_frames", NUM_HISTORY_FRAMES)),
            num_future_frames=int(table.get("num_future_frames", NUM_FUTURE_FRAMES)),
            frame_interval=_frame_interval(table.get("frame_interval", 1), path),
            has_route=bool(table.get("has_route", True)),
            description=str(table.get("description", "")),
            source=path,
            curation=curation,
            synthetic_scenes=table.get("synthetic_scenes"),
            reactive_all_mapping=parse_mapping(table.get("reactive_all_mapping"), path),
            max_scenes=_max_scenes(table.get("max_scenes"), path),
            include_synthetic_scenes=("reactive_all_mapping" in table
                                      or "synthetic_scene_tokens" in table),
            synthetic_scene_tokens=_string_list(table, "synthetic_scene_tokens", path),
        )
    except (TypeError, ValueError) as exc:
        raise DataError(path, f"bad value in [split] ({exc})") from None


def load_split(name: str, workspace: Workspace | None = None) -> SplitSpec:
    """The split `name` (see `split_candidates` for the lookup order), or a path to a split
    file (`.toml`, `.yaml`); a path that does not exist is a DataError naming it."""
    if name.endswith((".toml", *YAML_SUFFIXES)):
        if not Path(name).is_file():
            raise DataError(name, "split file not found")
        return read_split(Path(name))
    return read_split(split_path(name, workspace), name)


def _toml_list(values: Sequence[str]) -> str:
    return "[\n" + "".join(f"    {json.dumps(v)},\n" for v in values) + "]"


def write_split(path: Path, spec: SplitSpec) -> None:
    """Write `spec` as a split TOML (atomic)."""
    interval = '"none"' if spec.frame_interval is None else str(spec.frame_interval)
    lines = [
        "[split]",
        f"description = {json.dumps(spec.description)}",
        f"data_split = {json.dumps(spec.data_split)}",
        f"num_history_frames = {spec.num_history_frames}",
        f"num_future_frames = {spec.num_future_frames}",
        f"frame_interval = {interval}",
        f"has_route = {'true' if spec.has_route else 'false'}",
    ]
    if spec.logs is not None:
        lines.append(f"logs = {_toml_list(spec.logs)}")
    if spec.tokens is not None:
        lines.append(f"tokens = {_toml_list(spec.tokens)}")
    if spec.max_scenes is not None:
        lines.append(f"max_scenes = {spec.max_scenes}")
    if spec.synthetic_scene_tokens is not None:
        lines.append(f"synthetic_scene_tokens = {_toml_list(spec.synthetic_scene_tokens)}")
    if spec.synthetic_scenes is not None:
        lines.append(f"synthetic_scenes = {json.dumps(spec.synthetic_scenes)}")
    if spec.reactive_all_mapping is not None:
        groups = "".join(
            f"    [{json.dumps(now)}, {json.dumps(prev)}, "
            f"[{', '.join(f'[{json.dumps(a)}, {json.dumps(b)}]' for a, b in pairs)}]],\n"
            for now, prev, pairs in spec.reactive_all_mapping
        )
        lines.append(f"reactive_all_mapping = [\n{groups}]")
    if spec.curation is not None:
        lines += ["", "[curation]"]
        lines += [f"{key} = {toml_value(value)}" for key, value in spec.curation.items()]
    write_text(path, "\n".join(lines) + "\n")


def write_workspace_split(workspace: Workspace, spec: SplitSpec,
                          yaml_only: bool | None = None) -> None:
    """A split of the data root's world: `splits/<name>.toml` and the same split as navsim
    YAMLs in `train_test_split/`; YAMLs only when `yaml_only`, or (None) when the world was
    written so (`flowdrive synth --layout navsim`, `yaml_only_layout`)."""
    if yaml_only is None:
        yaml_only = yaml_only_layout(workspace)  # before this write makes the folders
    write_navsim_split(workspace_yaml_dir(workspace), spec)
    if not yaml_only:
        write_split(workspace_split_path(workspace, spec.name), spec)


def yaml_only_layout(workspace: Workspace) -> bool:
    """True when the data root's world keeps its splits as navsim YAMLs only: it has a
    `train_test_split/` folder and no `splits/` folder (`flowdrive synth --layout navsim`)."""
    return workspace_yaml_dir(workspace).is_dir() and not (workspace.raw / "splits").is_dir()


def check_data_root(workspace: Workspace, data_split: str) -> Path:
    """`navsim_logs/<data_split>/` of the data root, or a DataError naming what is missing."""
    root = workspace.raw
    if not (root / "navsim_logs").is_dir():
        where = "--data-root / $OPENSCENE_DATA_ROOT" if not workspace.reads_raw else "raw/"
        raise DataError(root, f"not a navsim data root ({where}): no navsim_logs/ folder "
                              "(navsim docs/install.md: navsim_logs/<split>/, sensor_blobs/"
                              "<split>/, maps/)")
    logs = workspace.logs_dir(data_split)
    if not logs.is_dir():
        raise DataError(logs, f"no logs of data split {data_split!r} under the data root")
    return logs


def load_scenes(workspace: Workspace, split: str | SplitSpec, progress: bool = True,
                failures: dict[str, str] | None = None) -> list[Scene]:
    """The scenes of a split: listed tokens in manifest order, else log by log in time order
    (at most `max_scenes` of them), then its synthetic scenes.

    A listed token that no log yields (missing, too short, no route) is a DataError. With a
    `failures` dict, an unreadable log (truncated, malformed) fails only its own scenes: each
    listed token it would have held is recorded there with the log's reason (the log itself
    when the split lists no tokens), and the other logs' scenes are returned.
    """
    spec = load_split(split, workspace) if isinstance(split, str) else split
    paths = log_paths(check_data_root(workspace, spec.data_split), spec.logs)
    scenes: list[Scene] = []
    bad_logs: dict[str, str] = {}
    quiet = not progress or len(paths) < LOG_BAR_MIN_LOGS
    for path in tqdm(paths, desc=f"reading {spec.name} logs", disable=quiet):
        try:
            scenes.extend(log_scenes(
                path, spec.num_history_frames, spec.num_future_frames, spec.frame_interval,
                spec.has_route,
            ))
        except DataError as exc:
            if failures is None:
                raise
            bad_logs[str(path)] = str(exc)
    stage_one = listed_scenes(spec, scenes, bad_logs, failures)
    if spec.max_scenes is not None:  # navsim filter_scenes stops loading there
        stage_one = stage_one[: spec.max_scenes]
    return stage_one + synthetic_scenes(workspace, spec, stage_one)


def listed_scenes(spec: SplitSpec, scenes: list[_Keyed], bad_logs: dict[str, str],
                  failures: dict[str, str] | None) -> list[_Keyed]:
    """The split's stage-1 scenes among those cut from its logs (see load_scenes); `scenes`
    may be `Scene`s or `scene_refs.SceneRef`s. `bad_logs`: log path -> why it did not parse."""
    if spec.tokens is None:
        if failures is not None:
            failures.update({f"log {Path(p).stem}": reason for p, reason in bad_logs.items()})
        return scenes
    by_token = scene_index(scenes)
    missing = [t for t in spec.tokens if t not in by_token]
    if missing and bad_logs and failures is not None:
        # a listed token no readable log yields belongs to one of the unreadable logs
        reason = "log unreadable: " + "; ".join(bad_logs.values())
        failures.update({t: reason for t in missing})
        return [by_token[t] for t in dict.fromkeys(spec.tokens) if t in by_token]
    if missing:
        raise DataError(spec.source or spec.name,
                        f"{len(missing)} tokens are not scenes of data split {spec.data_split!r}, "
                        f"e.g. {', '.join(missing[:3])}")
    return [by_token[t] for t in dict.fromkeys(spec.tokens)]


def synthetic_token_list(workspace: Workspace, spec: SplitSpec,
                         stage_one: Sequence[_Keyed] = ()) -> list[str]:
    """The synthetic scenes a split loads, as navsim's SceneLoader picks them: the listed
    `synthetic_scene_tokens`, else the two-stage mapping's (whose pairs
    are kept to those navsim scores reactively, split_yaml.py), else every synthetic scene of
    the folder that follows one of the stage-1 scenes (navsim `filter_synthetic_scenes`)."""
    if not spec.loads_synthetic:
        return []
    if spec.synthetic_scene_tokens is not None:
        return list(dict.fromkeys(spec.synthetic_scene_tokens))
    if spec.is_two_stage:
        return list(dict.fromkeys(spec.synthetic_tokens))
    from flowdrive_pipeline.navsim.synthetic import original_scene_token

    folder = workspace.synthetic_scenes_dir(spec.synthetic_scenes or "")
    ends = {s.final_token for s in stage_one}  # navsim: the stage-1 scenes' final frames
    return sorted(p.stem for p in folder.glob("*.pkl") if original_scene_token(p) in ends)


def synthetic_scene_paths(workspace: Workspace, spec: SplitSpec,
                          stage_one: Sequence[_Keyed] = ()) -> list[Path]:
    """The pickles of the synthetic scenes a split loads (`synthetic_token_list`), in order;
    a split without its synthetic folder is a DataError naming it."""
    tokens = synthetic_token_list(workspace, spec, stage_one)
    if not tokens:
        return []
    if spec.synthetic_scenes is None:
        raise DataError(spec.source or spec.name, "reactive_all_mapping needs synthetic_scenes")
    folder = workspace.synthetic_scenes_dir(spec.synthetic_scenes)
    if not folder.is_dir():
        raise DataError(folder, f"synthetic scenes of split {spec.name!r} not found")
    return [folder / f"{token}.pkl" for token in tokens]


def synthetic_scenes(workspace: Workspace, spec: SplitSpec,
                     stage_one: Sequence[Scene] = ()) -> list[Scene]:
    """The synthetic (stage-2) scenes of a split, from navsim's synthetic scene pickles; a
    token without its pickle is a DataError naming the file."""
    from flowdrive_pipeline.navsim.synthetic import read_synthetic_scene

    return [read_synthetic_scene(path, spec.synthetic_scenes or "")
            for path in synthetic_scene_paths(workspace, spec, stage_one)]  # fmt: skip


def scene_index(scenes: Sequence[_Keyed]) -> dict[str, _Keyed]:
    """token -> scene (tokens are unique within a split, as navsim keys scenes by token)."""
    return {scene.token: scene for scene in scenes}
