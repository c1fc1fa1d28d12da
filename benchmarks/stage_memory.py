"""Peak RSS of the parent process and of the whole process tree of the stages that read a split
(curate, cache, the metric-only cache, fields), for two checkouts of the code on one world.

    .venv/bin/python benchmarks/stage_memory.py --world data/scale/world-1000/raw \\
        --code /path/to/baseline --code . [--workdir data/stage-memory] [--workers 2]

Each checkout gets its own workspace under --workdir (the world's raw/ hard-linked: stages
write atomically, by rename, so the world is never modified; its curation manifest is dropped
so that curate runs) and runs, as `flowdrive` subprocesses with that checkout first on the
path: curate -> cache navtrain -> cache navtest -> metric cache navtrain_all -> fields
navtrain. Polled every 0.1 s: the parent's RSS, and the sum of the RSS of every live process
in its tree (pages shared by forked workers count once per process), as benchmarks/scale.py
measures it. Prints one row per stage and checkout, and the last checkout's peaks as a ratio
of the first's. The machine is shared: the 1-minute load average is printed beside each row.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import psutil

METRIC_CACHE = ("from flowdrive_pipeline.metric_cache.split import build_split_metric_cache;"
                "from flowdrive_pipeline.workspace import Workspace;import sys;"
                "build_split_metric_cache(Workspace.at(sys.argv[1]), sys.argv[2], 'process',"
                "int(sys.argv[3]))")


@dataclass
class Peak:
    parent_mb: float
    tree_mb: float
    wall_s: float
    load: float


class RssSampler(threading.Thread):
    """Polls a process tree: the peak RSS of its root, and of the sum over the tree."""

    def __init__(self, pid: int, period_s: float = 0.1) -> None:
        super().__init__(daemon=True)
        self.root, self.period_s = psutil.Process(pid), period_s
        self.parent = self.tree = 0
        self.done = threading.Event()

    def run(self) -> None:
        while not self.done.is_set():
            try:
                procs = [self.root, *self.root.children(recursive=True)]
                self.parent = max(self.parent, self.root.memory_info().rss)
            except psutil.NoSuchProcess:
                return
            total = 0
            for proc in procs:
                try:
                    total += proc.memory_info().rss
                except psutil.NoSuchProcess:
                    continue
            self.tree = max(self.tree, total)
            self.done.wait(self.period_s)


def measured(command: list[str], code: Path, log: Path) -> Peak:
    """Run one command (niced, one BLAS thread) with `code` first on the path."""
    env = {**os.environ, "PYTHONPATH": str(code), "OMP_NUM_THREADS": "1", "TQDM_DISABLE": "1"}
    start = time.perf_counter()
    with log.open("a") as out:
        out.write(f"\n$ {' '.join(command)}\n")
        out.flush()
        # no `nice` wrapper process: the sampler's root must be the stage's own Python
        child = subprocess.Popen(command, stdout=out, stderr=subprocess.STDOUT, env=env,
                                 cwd=code, preexec_fn=lambda: os.nice(15))  # noqa: PLW1509
        sampler = RssSampler(child.pid)
        sampler.start()
        code_ = child.wait()
        sampler.done.set()
        sampler.join()
    if code_ != 0:
        raise SystemExit(f"stage_memory: `{' '.join(command)}` exited {code_}; see {log}")
    return Peak(sampler.parent / 2**20, sampler.tree / 2**20, time.perf_counter() - start,
                os.getloadavg()[0])


def stage_commands(ws: Path, workers: int) -> dict[str, list[str]]:
    flowdrive = [sys.executable, "-m", "flowdrive_pipeline.cli"]
    run = ["-w", str(ws), "--workers", str(workers)]
    return {
        "curate": [*flowdrive, "curate", *run],
        "cache navtrain": [*flowdrive, "cache", "--split", "navtrain", "--no-metric-cache", *run],
        "cache navtest": [*flowdrive, "cache", "--split", "navtest", "--no-metric-cache", *run],
        "metric cache navtrain_all": [sys.executable, "-c", METRIC_CACHE, str(ws),
                                      "navtrain_all", str(workers)],
        "fields navtrain": [*flowdrive, "fields", "--split", "navtrain", *run],
    }


def fresh_workspace(world: Path, ws: Path) -> None:
    if ws.exists():
        shutil.rmtree(ws)
    ws.mkdir(parents=True)
    subprocess.run(["cp", "-al", str(world), str(ws / "raw")], check=True)
    (ws / "raw" / "curation" / "manifest.json").unlink(missing_ok=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--world", type=Path, required=True, help="a world's raw/ folder")
    parser.add_argument("--code", type=Path, action="append", required=True,
                        help="a checkout to measure (give two: baseline, then candidate)")
    parser.add_argument("--workdir", type=Path, default=Path("data/stage-memory"))
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    peaks: dict[str, dict[str, Peak]] = {}
    for i, code in enumerate(args.code):
        label = f"{i}-{code.resolve().name}"
        ws = (args.workdir / label).resolve()
        fresh_workspace(args.world.resolve(), ws)
        log = args.workdir / f"{label}.log"
        peaks[label] = {}
        for stage, command in stage_commands(ws, args.workers).items():
            peak = measured(command, code.resolve(), log)
            peaks[label][stage] = peak
            print(f"{label:>16} {stage:<26} parent {peak.parent_mb:7.1f} MB  tree "
                  f"{peak.tree_mb:7.1f} MB  {peak.wall_s:6.1f} s  load {peak.load:4.1f}",
                  flush=True)
    first, last = list(peaks.values())[0], list(peaks.values())[-1]
    print("\nlast / first checkout:")
    for stage in first:
        print(f"  {stage:<26} parent x{last[stage].parent_mb / first[stage].parent_mb:.2f}  "
              f"tree x{last[stage].tree_mb / first[stage].tree_mb:.2f}")


if __name__ == "__main__":
    main()
