"""Synthetic-world throughput: generation with every camera (8 at 640x360) + LiDAR + signal
heads, against the previous generator's default (3 cameras) measured in the same run, and
read-back (log pickles -> Scenes, sensor decoding excluded), in scenes per second.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/synth.py [--logs 4] [--frames 60] [--workers 2]

Targets: generation >= 4 scenes/s with 8 cameras at 640x360 on 2 cores (issue 9), reading
>= 50 scenes/s. Scenes per log = frames - 13. The 3-camera baseline is the generator's old
default sensor set (`CAM_L0,CAM_F0,CAM_R0`), run with today's code (signal heads included).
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

TARGET_GENERATE = 4.0  # scenes/s, 8 cameras at 640x360 on 2 cores
TARGET_READ = 50.0  # scenes/s
BASELINE_CAMERAS = "CAM_L0,CAM_F0,CAM_R0"  # the generator's default before all 8 were rendered


def row(name: str, ours: float, reference: float) -> str:
    return f"{name:<38} {ours:>10.2f} {reference:>10.2f} {ours / reference:>7.2f}x"


def generate(root: Path, config: SynthConfig) -> tuple[float, int, Workspace]:
    """(seconds, scenes, workspace) of one fresh world."""
    ws = Workspace.at(root)
    start = time.perf_counter()
    manifest = run_synth(config, ws)
    return time.perf_counter() - start, manifest.counts["navtrain"] + manifest.counts["navtest"], ws


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--logs", type=int, default=4)
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    common = {"logs": args.logs, "frames_per_log": args.frames, "workers": args.workers,
              "test_fraction": 0.0, "width": 640, "height": 360}
    with tempfile.TemporaryDirectory() as tmp:
        base_s, _, _ = generate(Path(tmp) / "base", SynthConfig(cameras=BASELINE_CAMERAS,
                                                                **common))
        full = SynthConfig(**common)  # every camera by default
        gen_s, n, ws = generate(Path(tmp) / "full", full)
        navsim_logs._read_log_cached.cache_clear()  # read from disk, not the in-process cache
        start = time.perf_counter()
        scenes = load_scenes(ws, "navtrain", progress=False)
        read_s = time.perf_counter() - start
    print(f"{n} scenes ({args.logs} logs x {args.frames} frames, 640x360, LiDAR, "
          f"{args.workers} workers)")
    print(f"{'scenes/s':<38} {'ours':>10} {'vs':>10} {'ratio':>8}")
    print(row(f"generate, {len(full.camera_list)} cams vs target", n / gen_s, TARGET_GENERATE))
    print(row("generate, 8 cams vs 3 cams (same run)", n / gen_s, n / base_s))
    print(row("read back (no sensor decoding)", len(scenes) / read_s, TARGET_READ))
    print(f"extrapolated: 1,000 scenes in {1000 / (n / gen_s) / 60:.1f} min on this machine")


if __name__ == "__main__":
    main()
