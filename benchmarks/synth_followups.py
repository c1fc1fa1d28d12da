"""Two-stage (navhard) cost per stage-2 scene, against the one-stage work on logged scenes
measured in the same run: generation (follow-ups vs logged frames), caching, and scoring
(stage 2 with reactive IDM traffic vs stage 1 of a one-stage navtest under log replay).

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/synth_followups.py [--logs 2] [--groups 1]

Each step runs in this process (one worker), and the CPU seconds it takes are measured, so the
numbers hold on a shared machine; the wall-clock seconds are printed beside them. A stage-2
scene of synth-followups costs a branch of the world's simulation from the group's now - 2 s
to 4 s + the route tail, plus the cameras and LiDAR of its history frames (shared by the
now/prev pair); a logged scene costs one simulated and rendered frame of its log.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from flowdrive_pipeline.cache.command import cache
from flowdrive_pipeline.metrics.command import evaluate
from flowdrive_pipeline.navsim.splits import load_split
from flowdrive_pipeline.synth.command import synth
from flowdrive_pipeline.synth.followups_command import synth_followups
from flowdrive_pipeline.workspace import Workspace


def timed(step: Callable[[], None]) -> tuple[float, float]:
    """(CPU seconds, wall seconds) of one in-process step."""
    cpu, wall = time.process_time(), time.perf_counter()
    step()
    return time.process_time() - cpu, time.perf_counter() - wall


def row(name: str, ours: float, reference: float) -> str:
    return f"{name:<40} {ours * 1000:>9.0f} {reference * 1000:>9.0f} {ours / reference:>7.2f}x"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--logs", type=int, default=2)
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--groups", type=int, default=1, help="stage-1 groups per test log")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "w"
        world = dict(workspace=root, logs=args.logs, frames_per_log=args.frames, seed=3,
                     test_fraction=0.5, workers=1)  # fmt: skip
        synth_cpu, synth_wall = timed(lambda: synth(**world))
        frames = args.logs * args.frames
        ws = Workspace.at(root)
        fu_cpu, fu_wall = timed(lambda: synth_followups(
            workspace=root, groups_per_log=args.groups, workers=1))  # fmt: skip
        split = load_split("navhard", ws)
        stage_two, stage_one = len(split.synthetic_tokens), len(split.tokens)
        logged = len(load_split("navtest", ws).tokens)
        cache_one, _ = timed(lambda: cache(workspace=root, split="navtest", workers=1,
                                           backend="serial"))  # fmt: skip
        cache_two, _ = timed(lambda: cache(workspace=root, split="navhard", workers=1,
                                           backend="serial"))  # fmt: skip
        score = dict(workspace=root, agent="constant-velocity", workers=1, backend="serial")
        eval_one, _ = timed(lambda: evaluate(split="navtest", **score))
        eval_two, _ = timed(lambda: evaluate(split="navhard", **score))
    total = stage_one + stage_two
    print(f"world: {args.logs} logs x {args.frames} frames (8 cameras 640x360 + LiDAR); navhard: "
          f"{stage_one} stage-1 + {stage_two} stage-2 scenes; navtest: {logged} scenes")
    print(f"{'CPU ms per scene':<40} {'stage 2':>9} {'logged':>9} {'ratio':>8}")
    print(row("generate (follow-up vs logged frame)", fu_cpu / stage_two, synth_cpu / frames))
    print(row("cache (navhard vs navtest)", cache_two / total, cache_one / logged))
    print(row("evaluate CV (two-stage vs one-stage)", eval_two / total, eval_one / logged))
    print(f"wall clock here: follow-ups {fu_wall:.1f} s ({fu_wall / stage_two:.2f} s per stage-2 "
          f"scene), world {synth_wall:.1f} s")


if __name__ == "__main__":
    main()
