"""Memory of a split's parsed scenes: frames sharing a log's equal values (`logs.Interner`)
against every frame owning its own objects (how they were parsed before), same logs, one run;
and of the split as refs (`navsim.scene_refs.index_split`), what the stages that read a split
(cache, fields, the metric cache, curate) keep in their main process instead of its scenes.

    .venv/bin/python benchmarks/scene_memory.py [--world data --split navtrain]
    .venv/bin/python benchmarks/scene_memory.py --world data --rss scenes   # then: --rss refs

`--rss scenes|refs` instead prints how much this process's peak RSS grows while it lists the
split as scenes (`load_scenes`) or as refs (run once each: a peak only grows).

Without `--world` it generates a small world (4 logs x 60 frames, 8 small cameras + LiDAR) in a
temporary folder. Measured on the demo world's navtrain (68 logs, 1,271 scenes): 152 MB (120 KB
per scene) unshared, 27.5 MB (21.6 KB) shared: 5.5x. On the 1,034-scene world of
`benchmarks/scale.py` (navtrain_all, 846 scenes): see docs/benchmarks.md, "Streaming".
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import tracemalloc
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from flowdrive_pipeline.navsim import logs  # noqa: E402
from flowdrive_pipeline.navsim.splits import load_scenes  # noqa: E402
from flowdrive_pipeline.workspace import Workspace  # noqa: E402


class NoSharing(logs.Interner):
    """Every value its own object, arrays as views of the unpickled buffers (the old parse)."""

    def array(self, value: Any, *shape: int) -> np.ndarray:
        return np.asarray(value, dtype=np.float64).reshape(shape)

    def value(self, value: Any) -> Any:
        return value


def traced_megabytes(ws: Workspace, split: str, interner: type[logs.Interner]) -> tuple[float, int]:
    """(MB held by the loaded scenes, number of scenes) with frames parsed by `interner`."""
    logs.Interner = interner  # type: ignore[misc]  # what _read_log_cached builds per log
    logs._read_log_cached.cache_clear()
    tracemalloc.start()
    scenes = load_scenes(ws, split)
    held = tracemalloc.get_traced_memory()[0] / 1e6
    tracemalloc.stop()
    return held, len(scenes)


def traced_refs(ws: Workspace, split: str) -> tuple[float, float]:
    """(MB of the split's refs with cache sensor stamps, peak MB while reading them). The refs'
    size is summed over their distinct objects (strings a log's refs share count once): the
    traced total would also count what the first read of a log allocates once per process."""
    from flowdrive_pipeline.cache.stage import SensorStamp
    from flowdrive_pipeline.navsim.scene_refs import index_split

    tracemalloc.start()
    refs = index_split(ws, split, stamp=SensorStamp(ws))
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    distinct = {id(o): sys.getsizeof(o) for ref in refs
                for o in (ref, *(getattr(ref, name) for name in ref.__slots__))}
    return (sys.getsizeof(refs) + sum(distinct.values())) / 1e6, peak / 1e6


def peak_rss_growth(ws: Workspace, split: str, kind: str) -> None:
    """Print the growth of this process's peak RSS while it lists `split` as `kind`."""
    import resource

    from flowdrive_pipeline.cache.stage import SensorStamp
    from flowdrive_pipeline.navsim.scene_refs import index_split

    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    held = (load_scenes(ws, split, progress=False) if kind == "scenes"
            else index_split(ws, split, stamp=SensorStamp(ws)))
    after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"{len(held)} {split} scenes as {kind}: peak RSS {before:.1f} -> {after:.1f} MB "
          f"(+{after - before:.1f})")


def small_world(root: Path) -> None:
    subprocess.run([sys.executable, "-m", "flowdrive_pipeline.cli", "synth", "-w", str(root),
                    "--logs", "4", "--frames-per-log", "60", "--width", "160", "--height", "90"],
                   check=True, capture_output=True)  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--world", type=Path, help="a workspace (default: a small new world)")
    parser.add_argument("--split", default="navtrain")
    parser.add_argument("--rss", choices=("scenes", "refs"), help="peak RSS growth instead")
    args = parser.parse_args()
    if args.rss is not None:
        if args.world is None:
            parser.error("--rss needs --world")
        peak_rss_growth(Workspace.at(args.world), args.split, args.rss)
        return
    shared_cls = logs.Interner
    with tempfile.TemporaryDirectory() as tmp:
        root = args.world or Path(tmp)
        if args.world is None:
            small_world(root)
        ws = Workspace.at(root)
        unshared, n = traced_megabytes(ws, args.split, NoSharing)
        shared, _ = traced_megabytes(ws, args.split, shared_cls)
        logs.Interner = shared_cls  # type: ignore[misc]
        refs, refs_peak = traced_refs(ws, args.split)
    print(f"{n} {args.split} scenes: unshared {unshared:.1f} MB ({unshared * 1e3 / n:.1f} KB "
          f"per scene), shared {shared:.1f} MB ({shared * 1e3 / n:.1f} KB): "
          f"{unshared / shared:.1f}x less")  # fmt: skip
    print(f"as refs: {refs:.2f} MB ({refs * 1e3 / n:.2f} KB per scene, {shared / refs:.0f}x less "
          f"than the shared scenes), {refs_peak:.1f} MB at the peak of reading them (one log)")


if __name__ == "__main__":
    main()
