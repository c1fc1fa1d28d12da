"""A split as small per-scene references, and batches of them that workers load themselves.

    refs = index_split(workspace, "navtrain", failures=failures)   # list[SceneRef], small
    batches = scene_batches(refs, cut, rows=range(len(refs)), max_scenes=16)
    for ref, scene, error in batches[0].load():                     # in a worker
        ...

A parsed scene is ~21.6 KB (benchmarks/scene_memory.py), so a stage whose parent listed a
NAVSIM navtrain (103k scenes) as `Scene`s held ~2.2 GB and pickled every scene to its workers.
A `SceneRef` (~0.4 KB) is what a stage's parent needs of a scene: its token, log, map, the
columns of the cache's `scenes.parquet`, optionally a stamp, and where a worker finds it again.
`index_split` reads the split log by log (on the stage's workers when given a runner) and gives
exactly the scenes, order and failures of `splits.load_scenes`; a `SceneBatch` is one log's run
of them (or a synthetic scene), parsed again by the worker that gets it.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

from flowdrive_pipeline.errors import DataError
from flowdrive_pipeline.navsim.logs import cut_scenes, log_paths, parse_log
from flowdrive_pipeline.navsim.scene import Scene
from flowdrive_pipeline.navsim.splits import (
    LOG_BAR_MIN_LOGS,
    SplitSpec,
    check_data_root,
    listed_scenes,
    load_split,
    synthetic_scene_paths,
)
from flowdrive_pipeline.parallel import ITEM_ERRORS, item_error, run_items
from flowdrive_pipeline.workspace import Workspace

# Scenes per batch: a worker parses the batch's log once for them (a 60-frame log: 30 ms CPU,
# against ~40 ms per cached sample, so ~2 % at 32), and holds their results (a cache sample is
# ~0.1-1 MB encoded) until it hands the batch back.
SCENES_PER_BATCH = 32
# Parsed logs a worker keeps: the batches of one log mostly follow each other, and keeping
# more would grow every worker by whole logs.
_CUT_CACHE_SIZE = 2


@dataclass(frozen=True, slots=True)
class SceneRef:
    """One scene of a split, without its frames."""

    token: str
    log_name: str
    map_name: str
    data_split: str
    timestamp: int  # of the current frame, microseconds
    previous_token: str | None
    scene_token: str
    final_token: str  # the last frame's token (navsim pairs synthetic scenes with it)
    source: str  # the log pickle the scene is cut from, or its synthetic scene pickle
    synthetic: bool = False
    stamp: str = ""  # what `index_split(stamp=...)` computed of the scene

    @classmethod
    def of(cls, scene: Scene, source: str, synthetic: bool = False,
           stamp: Callable[[Scene], str] | None = None) -> SceneRef:
        current = scene.current
        return cls(scene.token, scene.log_name, scene.map_name, scene.data_split,
                   current.timestamp, scene.previous_token, current.scene_token,
                   scene.final_token, source, synthetic, stamp(scene) if stamp else "")


@dataclass(frozen=True)
class SceneCut:
    """How a split cuts its logs into scenes (navsim SceneFilter's frame fields)."""

    num_history: int
    num_future: int
    frame_interval: int | None
    has_route: bool

    @classmethod
    def of(cls, spec: SplitSpec) -> SceneCut:
        return cls(spec.num_history_frames, spec.num_future_frames, spec.frame_interval,
                   spec.has_route)

    def log_scenes(self, path: Path) -> list[Scene]:
        """The scenes of one log, parsed afresh (no per-process cache of 64 logs)."""
        return cut_scenes(parse_log(path), path.parent.name, self.num_history, self.num_future,
                          self.frame_interval, self.has_route)


@dataclass(frozen=True)
class IndexLog:
    """Picklable: a log -> its scenes' refs, or (path, problem) of a log that does not parse."""

    cut: SceneCut
    stamp: Callable[[Scene], str] | None = None

    def __call__(self, item: tuple[int, Path]) -> tuple[list[SceneRef], tuple[str, str] | None]:
        path = item[1]
        try:
            scenes = self.cut.log_scenes(path)
        except DataError as exc:
            return [], (exc.path, exc.problem)
        source = str(path)  # one string shared by the log's refs
        return [SceneRef.of(s, source, stamp=self.stamp) for s in scenes], None


def index_split(workspace: Workspace, split: str | SplitSpec, *,
                failures: dict[str, str] | None = None,
                stamp: Callable[[Scene], str] | None = None,
                run_kwargs: dict[str, Any] | None = None) -> list[SceneRef]:
    """`splits.load_scenes` as refs: the same scenes in the same order, the same DataErrors and
    `failures`. The logs are read one at a time, by `run_kwargs`' workers (default: here);
    `stamp(scene)` (picklable) is stored in each ref."""
    spec = load_split(split, workspace) if isinstance(split, str) else split
    paths = log_paths(check_data_root(workspace, spec.data_split), spec.logs)
    listed = None if spec.tokens is None else set(spec.tokens)
    per_log: dict[int, list[SceneRef]] = {}
    bad_logs: dict[int, tuple[str, str]] = {}
    kwargs = {"backend": "serial", "progress": False, **(run_kwargs or {})}
    kwargs.update(desc=f"reading {spec.name} logs",
                  progress=kwargs["progress"] and len(paths) >= LOG_BAR_MIN_LOGS)
    for outcome in run_items(IndexLog(SceneCut.of(spec), stamp), list(enumerate(paths)),
                             **kwargs):
        index = outcome.item[0]
        refs, bad = outcome.value if outcome.ok else ([], (str(paths[index]), outcome.error))
        if bad is not None:
            bad_logs[index] = bad
        # keep only the listed scenes: the parent never holds a log's unlisted ones
        per_log[index] = refs if listed is None else [r for r in refs if r.token in listed]
    if bad_logs and failures is None:
        path, problem = bad_logs[min(bad_logs)]  # the first, as load_scenes stops there
        raise DataError(path, problem)
    refs = [ref for index in sorted(per_log) for ref in per_log[index]]
    reasons = {str(paths[i]): "{}: {}".format(*bad_logs[i]) for i in sorted(bad_logs)}
    stage_one = listed_scenes(spec, refs, reasons, failures)
    if spec.max_scenes is not None:  # navsim filter_scenes stops loading there
        stage_one = stage_one[: spec.max_scenes]
    return stage_one + synthetic_refs(workspace, spec, stage_one, stamp)


def synthetic_refs(workspace: Workspace, spec: SplitSpec, stage_one: Sequence[SceneRef],
                   stamp: Callable[[Scene], str] | None) -> list[SceneRef]:
    """Refs of the split's synthetic scenes (`splits.synthetic_scenes`), read one at a time."""
    from flowdrive_pipeline.navsim.synthetic import read_synthetic_scene

    return [SceneRef.of(read_synthetic_scene(path, spec.synthetic_scenes or ""), str(path),
                        synthetic=True, stamp=stamp)
            for path in synthetic_scene_paths(workspace, spec, stage_one)]  # fmt: skip


@dataclass(frozen=True)
class SceneBatch:
    """Scenes a worker loads itself: refs of one log's run (or synthetic scenes), in output
    order, with their rows in the stage's store. `scenes` carries them instead, for callers
    that hand a stage scenes made in memory."""

    refs: tuple[SceneRef, ...]
    cut: SceneCut
    rows: tuple[int, ...] = ()
    scenes: tuple[Scene, ...] | None = None

    def __len__(self) -> int:
        return len(self.refs)

    def load(self) -> Iterator[tuple[SceneRef, Scene | None, str | None]]:
        """(ref, scene, None) per ref, or (ref, None, reason) for a scene that cannot be
        loaded: its log does not parse (every scene of it fails) or no longer holds it."""
        if self.scenes is not None:
            yield from ((ref, scene, None) for ref, scene in zip(self.refs, self.scenes,
                                                                 strict=True))
            return
        broken: dict[str, str] = {}  # source -> reason: a log that does not parse, once
        for ref in self.refs:
            if ref.source in broken:
                yield ref, None, broken[ref.source]
                continue
            try:
                yield ref, self._scene(ref), None
            except ITEM_ERRORS as exc:
                if not (ref.synthetic or isinstance(exc, _Missing)):
                    broken[ref.source] = item_error(exc)
                yield ref, None, item_error(exc)

    def _scene(self, ref: SceneRef) -> Scene:
        if ref.synthetic:
            from flowdrive_pipeline.navsim.synthetic import read_synthetic_scene

            return read_synthetic_scene(Path(ref.source), ref.data_split)
        scenes = _cut_log(ref.source, self.cut, _stat(ref.source))
        if ref.token not in scenes:
            raise _Missing(ref.source, f"scene {ref.token} is no longer in this log: rerun "
                                       "the stage")
        return scenes[ref.token]


class _Missing(DataError):
    """One scene gone from a log that parses (the log's other scenes still load)."""


def _stat(path: str) -> tuple[int, int]:
    try:
        stat = Path(path).stat()
    except OSError:
        raise DataError(path, "log pickle not found") from None
    return stat.st_mtime_ns, stat.st_size


@lru_cache(maxsize=_CUT_CACHE_SIZE)
def _cut_log(path: str, cut: SceneCut, stat: tuple[int, int]) -> dict[str, Scene]:
    del stat  # cache key only: a rewritten log is parsed again
    return {scene.token: scene for scene in cut.log_scenes(Path(path))}


def scene_batches(refs: Sequence[SceneRef], cut: SceneCut, rows: Sequence[int],
                  max_scenes: int | None = None) -> list[SceneBatch]:
    """`refs[i]` at `rows[i]` cut into batches of consecutive refs from one source, at most
    `max_scenes` each: a worker parses a log once for its whole run of scenes."""
    batches: list[SceneBatch] = []
    start = 0
    for end in range(1, len(refs) + 1):
        full = max_scenes is not None and end - start >= max_scenes
        if end == len(refs) or full or refs[end].source != refs[start].source:
            batches.append(SceneBatch(tuple(refs[start:end]), cut, tuple(rows[start:end])))
            start = end
    return batches


RowBatcher = Callable[[list[int]], list[SceneBatch]]  # store rows -> the batches computing them


def row_batcher(refs: Mapping[int, SceneRef], spec: SplitSpec) -> RowBatcher:
    """`fill_rows`' batches of a split read as refs (store row -> ref): runs of one log, at
    most SCENES_PER_BATCH each; a row without a ref (its log unreadable) is left out."""
    cut = SceneCut.of(spec)

    def batches(rows: list[int]) -> list[SceneBatch]:
        rows = [row for row in rows if row in refs]
        return scene_batches([refs[row] for row in rows], cut, rows, SCENES_PER_BATCH)

    return batches


def held_batcher(scenes: Sequence[Scene]) -> RowBatcher:
    """`fill_rows`' batches of scenes made in memory (store row i = `scenes[i]`)."""
    return lambda rows: inline_batches([scenes[row] for row in rows], rows)


def inline_batches(scenes: Sequence[Scene], rows: Sequence[int]) -> list[SceneBatch]:
    """One batch per scene made in memory (tests, callers that already hold the scenes)."""
    cut = SceneCut(1, 0, 1, False)  # unused: the scenes travel with the batch
    return [SceneBatch((SceneRef.of(scene, ""),), cut, (row,), (scene,))
            for scene, row in zip(scenes, rows, strict=True)]
