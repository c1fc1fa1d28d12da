"""Memory of a split's parsed scenes: frames sharing a log's equal values (`logs.Interner`)
against every frame owning its own objects (how they were parsed before), same logs, one run.

The stages that list a split (cache, fields, the metric cache, curate) hold every scene, and so
every frame of its logs, in their main process: this is what grows with the split.

    .venv/bin/python benchmarks/scene_memory.py [--world data --split navtrain]

Without `--world` it generates a small world (4 logs x 60 frames, 8 small cameras + LiDAR) in a
temporary folder. Measured on the demo world's navtrain (68 logs, 1,271 scenes): 152 MB (120 KB
per scene) unshared, 27.5 MB (21.6 KB) shared: 5.5x.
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


def small_world(root: Path) -> None:
    subprocess.run([sys.executable, "-m", "flowdrive_pipeline.cli", "synth", "-w", str(root),
                    "--logs", "4", "--frames-per-log", "60", "--width", "160", "--height", "90"],
                   check=True, capture_output=True)  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--world", type=Path, help="a workspace (default: a small new world)")
    parser.add_argument("--split", default="navtrain")
    args = parser.parse_args()
    shared_cls = logs.Interner
    with tempfile.TemporaryDirectory() as tmp:
        root = args.world or Path(tmp)
        if args.world is None:
            small_world(root)
        ws = Workspace.at(root)
        unshared, n = traced_megabytes(ws, args.split, NoSharing)
        shared, _ = traced_megabytes(ws, args.split, shared_cls)
    logs.Interner = shared_cls  # type: ignore[misc]
    print(f"{n} {args.split} scenes: unshared {unshared:.1f} MB ({unshared * 1e3 / n:.1f} KB "
          f"per scene), shared {shared:.1f} MB ({shared * 1e3 / n:.1f} KB): "
          f"{unshared / shared:.1f}x less")  # fmt: skip


if __name__ == "__main__":
    main()
