"""Synthetic-world throughput: generation (3 cameras + LiDAR at the default resolution) and
read-back (log pickles -> Scenes, sensor decoding excluded), in scenes per second.

    .venv/bin/python benchmarks/synth.py [--logs 2] [--frames 30] [--workers 2]

Targets (the baselines printed beside our numbers): 1,000 scenes with 3 cameras and LiDAR in
10 minutes (1.67 scenes/s), and reading >= 50 scenes/s. Scenes per log = frames - 13.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from flowdrive_pipeline.navsim import logs as navsim_logs
from flowdrive_pipeline.navsim.splits import load_scenes
from flowdrive_pipeline.synth.stage import SynthConfig, run_synth
from flowdrive_pipeline.workspace import Workspace

TARGET_GENERATE = 1000 / 600.0  # scenes/s
TARGET_READ = 50.0  # scenes/s


def row(name: str, ours: float, target: float) -> str:
    return f"{name:<34} {ours:>10.2f} {target:>10.2f} {ours / target:>7.2f}x"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--logs", type=int, default=2)
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--workers", type=int, default=0)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        ws = Workspace.at(Path(tmp) / "data")
        config = SynthConfig(logs=args.logs, frames_per_log=args.frames, workers=args.workers,
                             test_fraction=0.0)
        start = time.perf_counter()
        manifest = run_synth(config, ws)
        gen_s = time.perf_counter() - start
        n = manifest.counts["navtrain"] + manifest.counts["navtest"]
        navsim_logs._read_log_cached.cache_clear()  # read from disk, not the in-process cache
        start = time.perf_counter()
        scenes = load_scenes(ws, "navtrain", progress=False)
        read_s = time.perf_counter() - start
    print(f"{n} scenes ({args.logs} logs x {args.frames} frames, {config.width}x{config.height}, "
          f"cameras {config.cameras}, LiDAR)")
    print(f"{'scenes/s':<34} {'ours':>10} {'target':>10} {'ratio':>8}")
    print(row("generate (3 cams + LiDAR)", n / gen_s, TARGET_GENERATE))
    print(row("read back (no sensor decoding)", len(scenes) / read_s, TARGET_READ))
    print(f"extrapolated: 1,000 scenes in {1000 / (n / gen_s) / 60:.1f} min on this machine")


if __name__ == "__main__":
    main()
