"""Split manifests: which logs and scene tokens form navtrain, navtest, ... (manifests/splits/).

    spec = load_split("navtest", workspace)       # workspace raw/splits/ first, then the repo
    scenes = load_scenes(workspace, "navtest")     # list[Scene], deterministic order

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
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from tqdm import tqdm

from flowdrive_pipeline.atomic import write_text
from flowdrive_pipeline.config import toml_value
from flowdrive_pipeline.errors import DataError
from flowdrive_pipeline.navsim.logs import log_paths, log_scenes
from flowdrive_pipeline.navsim.scene import NUM_FUTURE_FRAMES, NUM_HISTORY_FRAMES, Scene
from flowdrive_pipeline.workspace import SPLITS_DIR, Workspace

_KEYS = frozenset({"data_split", "logs", "tokens", "num_history_frames", "num_future_frames",
                   "frame_interval", "has_route", "description", "synthetic_scenes",
                   "reactive_all_mapping"})
# navsim reactive_all_mapping: (now, prev, ((syn_now, syn_prev), ...)) per stage-1 group
TwoStageGroup = tuple[str, str, tuple[tuple[str, str], ...]]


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

    synthetic_scenes: str | None = None  # folder of stage-2 scenes (two-stage splits only)
    reactive_all_mapping: tuple[TwoStageGroup, ...] | None = None

    @property
    def is_two_stage(self) -> bool:
        return self.reactive_all_mapping is not None

    @property
    def synthetic_tokens(self) -> tuple[str, ...]:
        """Stage-2 tokens in mapping order (syn_now, syn_prev of each pair)."""
        groups = self.reactive_all_mapping or ()
        return tuple(t for _, _, pairs in groups for pair in pairs for t in pair)


def workspace_split_path(workspace: Workspace, name: str) -> Path:
    """`<workspace>/raw/splits/<name>.toml`: splits of one dataset (the synth world's)."""
    return workspace.raw / "splits" / f"{name}.toml"


def split_path(name: str, workspace: Workspace | None = None) -> Path:
    """The manifest for `name`: the workspace's raw/splits/ first, then manifests/splits/."""
    candidates = [SPLITS_DIR / f"{name}.toml"]
    if workspace is not None:
        candidates.insert(0, workspace_split_path(workspace, name))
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


def _mapping(value: object, path: Path) -> tuple[TwoStageGroup, ...] | None:
    """navsim's reactive_all_mapping, checked: [now, prev, [[syn_now, syn_prev], ...]] each."""
    if value is None:
        return None
    try:
        groups = []
        for now, prev, pairs in value:  # type: ignore[misc, union-attr]
            checked = tuple((str(a), str(b)) for a, b in pairs)
            groups.append((str(now), str(prev), checked))
    except (TypeError, ValueError) as exc:
        raise DataError(path, f"reactive_all_mapping: expected [now, prev, [[syn_now, syn_prev],"
                              f" ...]] per group ({exc})") from None
    return tuple(groups)


def read_split(path: Path, name: str | None = None) -> SplitSpec:
    """Parse one split TOML."""
    path = Path(path)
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
            reactive_all_mapping=_mapping(table.get("reactive_all_mapping"), path),
        )
    except (TypeError, ValueError) as exc:
        raise DataError(path, f"bad value in [split] ({exc})") from None


def load_split(name: str, workspace: Workspace | None = None) -> SplitSpec:
    """The split `name` (see `split_path` for the lookup order), or a path to a TOML file."""
    if name.endswith(".toml"):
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


def load_scenes(workspace: Workspace, split: str | SplitSpec, progress: bool = True,
                failures: dict[str, str] | None = None) -> list[Scene]:
    """The scenes of a split: listed tokens in manifest order, else log by log in time order.

    A listed token that no log yields (missing, too short, no route) is a DataError. With a
    `failures` dict, an unreadable log (truncated, malformed) fails only its own scenes: each
    listed token it would have held is recorded there with the log's reason (the log itself
    when the split lists no tokens), and the other logs' scenes are returned.
    """
    spec = load_split(split, workspace) if isinstance(split, str) else split
    paths = log_paths(workspace.logs_dir(spec.data_split), spec.logs)
    scenes: list[Scene] = []
    bad_logs: dict[str, str] = {}
    quiet = not progress or len(paths) < 20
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
    if spec.tokens is None:
        if failures is not None:
            failures.update({f"log {Path(p).stem}": reason for p, reason in bad_logs.items()})
        return scenes + synthetic_scenes(workspace, spec)
    by_token = scene_index(scenes)
    missing = [t for t in spec.tokens if t not in by_token]
    if missing and bad_logs and failures is not None:
        # a listed token no readable log yields belongs to one of the unreadable logs
        reason = "log unreadable: " + "; ".join(bad_logs.values())
        failures.update({t: reason for t in missing})
        return ([by_token[t] for t in dict.fromkeys(spec.tokens) if t in by_token]
                + synthetic_scenes(workspace, spec))
    if missing:
        raise DataError(spec.source or spec.name,
                        f"{len(missing)} tokens are not scenes of data split {spec.data_split!r}, "
                        f"e.g. {', '.join(missing[:3])}")
    return [by_token[t] for t in dict.fromkeys(spec.tokens)] + synthetic_scenes(workspace, spec)


def synthetic_scenes(workspace: Workspace, spec: SplitSpec) -> list[Scene]:
    """The stage-2 scenes of a two-stage split, from navsim's synthetic scene pickles."""
    if not spec.is_two_stage:
        return []
    from flowdrive_pipeline.navsim.synthetic import read_synthetic_scene

    if spec.synthetic_scenes is None:
        raise DataError(spec.source or spec.name, "reactive_all_mapping needs synthetic_scenes")
    folder = workspace.synthetic_scenes_dir(spec.synthetic_scenes)
    return [
        read_synthetic_scene(folder / f"{token}.pkl", spec.synthetic_scenes)
        for token in dict.fromkeys(spec.synthetic_tokens)
    ]


def scene_index(scenes: Sequence[Scene]) -> dict[str, Scene]:
    """token -> scene (tokens are unique within a split, as navsim keys scenes by token)."""
    return {scene.token: scene for scene in scenes}
