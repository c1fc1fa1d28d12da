"""Cost of every stage as the world grows: wall time, CPU time and peak RSS per scene.

    .venv/bin/python benchmarks/scale.py --sizes 250 500 1000 [--workdir data/scale]
        [--configs w1 w2 ray2] [--frames-per-log 60]

For each size N a world of ~N uncurated scenes (8 cameras 640x360 + LiDAR, `flowdrive synth`
defaults otherwise) is generated once under <workdir>/world-<N>/raw and reused by later runs.
Each configuration gets its own workspace beside it (raw/ hard-linked: every stage writes
atomically, by rename, so the shared world is never modified) and runs the pipeline as
`flowdrive` subprocesses, in order:

    curate -> cache (navtrain, navtest; features only) -> metric cache (navtrain, navtest, from
    raw/) -> anchors -> fields (navtrain) -> [train: tiny, 64 samples, 1 epoch; setup] ->
    predict (navtest) -> evaluate (navtest) -> [follow-ups: synth-followups + cache navhard;
    setup] -> evaluate two-stage (navhard, constant velocity) -> report (table main)

Configurations: w1 = process pool, 1 worker; w2 = 2 workers; ray2 = `--backend ray --workers 2`
(a local Ray instance started by each command, so its start-up is part of Ray's overhead).
Stages without workers (anchors, train, predict, report) run the same way in every
configuration. Synth runs once per world, with 2 workers.

Measured per stage (the sum over its commands): wall time; CPU time of the whole process tree
(the larger of getrusage(RUSAGE_CHILDREN) and the psutil-polled sum over every process seen in
the tree, as orphaned pool helpers escape the first); peak RSS of the tree (the largest sum of
the RSS of every live process in it, polled every 0.1 s; pages shared by forked workers count
once per process). Per scene = divided by the scenes the stage processes (its split's size).
The load average is recorded beside each stage: the machine is shared, so wall time is only
comparable within a run, and CPU time is the steadier figure.

Writes <workdir>/scale.csv (one row per size x configuration x stage, appended across runs,
a rerun replacing its rows, with the MB each stage wrote) and <workdir>/scale.png (log-log
per-scene costs against scenes). `--project` prints, from the CSV, the growth table (per-scene
CPU and peak RSS at each size), the workers table (parallel efficiency, Ray's overhead) and
the time and disk of each stage on NAVSIM's navtrain / navtest, from the marginal per-scene
cost (the slope over the sizes, so that start-up is not counted per scene).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import resource
import shutil
import subprocess
import sys
import threading
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import psutil

REPO = Path(__file__).resolve().parents[1]
FLOWDRIVE = [sys.executable, "-m", "flowdrive_pipeline.cli"]
SCENES_PER_LOG_MARGIN = 13  # a log of F frames holds F - 13 scenes (4 history + 8 future + 1)
CONFIGS = {"w1": ("process", 1), "w2": ("process", 2), "ray2": ("ray", 2)}
STAGES = ("synth", "curate", "cache", "metric cache", "anchors", "fields", "train (setup)",
          "predict", "evaluate", "follow-ups (setup)", "evaluate two-stage", "report")
METRIC_CACHE = ("from flowdrive_pipeline.metric_cache.split import build_split_metric_cache;"
                "from flowdrive_pipeline.workspace import Workspace;import sys;"
                "build_split_metric_cache(Workspace.at(sys.argv[1]), sys.argv[2], sys.argv[3],"
                "int(sys.argv[4]))")


@dataclass
class Measure:
    wall_s: float = 0.0
    cpu_s: float = 0.0
    peak_rss_mb: float = 0.0
    load: float = 0.0  # 1-minute load average at the end

    def add(self, other: Measure) -> None:
        self.wall_s += other.wall_s
        self.cpu_s += other.cpu_s
        self.peak_rss_mb = max(self.peak_rss_mb, other.peak_rss_mb)
        self.load = other.load


class CommandFailed(RuntimeError):
    pass


class TreeSampler(threading.Thread):
    """Polls a process tree: the peak of its summed RSS, the last CPU time of each process."""

    def __init__(self, pid: int, period_s: float = 0.1) -> None:
        super().__init__(daemon=True)
        self.root, self.period_s = psutil.Process(pid), period_s
        self.peak_rss = 0
        self.cpu: dict[tuple[int, float], float] = {}  # (pid, start) -> user + system s
        self.done = threading.Event()

    def run(self) -> None:
        while not self.done.is_set():
            try:
                procs = [self.root, *self.root.children(recursive=True)]
            except psutil.NoSuchProcess:
                return
            rss = 0
            for proc in procs:
                try:
                    with proc.oneshot():
                        rss += proc.memory_info().rss
                        times = proc.cpu_times()
                        self.cpu[(proc.pid, proc.create_time())] = times.user + times.system
                except psutil.NoSuchProcess:
                    continue
            self.peak_rss = max(self.peak_rss, rss)
            self.done.wait(self.period_s)


NICE = 15  # the stages' niceness (--nice): 15 leaves a shared machine to its other work


def measured(command: list[str], log: Path) -> Measure:
    """Run one command (niced, one BLAS thread per process), measuring its process tree."""
    # Ray starts its workers at niceness 15 (RayConfig worker_niceness), which on a shared
    # machine ranks them below the process pool's workers; 0 measures Ray, not the priority
    env = {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1", "TQDM_DISABLE": "1",
           "RAY_worker_niceness": "0"}  # fmt: skip
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    with log.open("a") as out:
        out.write(f"\n$ {' '.join(command)}\n")
        out.flush()
        child = subprocess.Popen(["nice", "-n", str(NICE), *command], stdout=out,
                                 stderr=subprocess.STDOUT, env=env, cwd=REPO)  # fmt: skip
        sampler = TreeSampler(child.pid)
        sampler.start()
        code = child.wait()
        sampler.done.set()
        sampler.join()
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if code != 0:
        raise CommandFailed(f"scale: `{' '.join(command)}` exited {code}; see {log}")
    waited = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return Measure(wall, max(waited, sum(sampler.cpu.values())), sampler.peak_rss / 2**20,
                   os.getloadavg()[0])  # fmt: skip


def stage_commands(ws: Path, backend: str, workers: int) -> dict[str, list[list[str]]]:
    """The flowdrive commands of each stage (synth excluded: it runs once per world)."""
    w = ["-w", str(ws)]
    run = ["--backend", backend, "--workers", str(workers)]
    mc = [sys.executable, "-c", METRIC_CACHE, str(ws)]
    tiny = ["train", "--config", "manifests/experiments/tiny.toml", "--run", "tiny-s0",
            "--epochs", "1", "--max-train-samples", "64", "--workspace", str(ws)]
    return {
        "curate": [[*FLOWDRIVE, "curate", *w, *run]],
        "cache": [[*FLOWDRIVE, "cache", *w, "--split", s, "--no-metric-cache", *run]
                  for s in ("navtrain", "navtest")],
        "metric cache": [[*mc, s, backend, str(workers)] for s in ("navtrain", "navtest")],
        "anchors": [[*FLOWDRIVE, "anchors", *w, "--k", "20"]],
        "fields": [[*FLOWDRIVE, "fields", *w, "--split", "navtrain", *run]],
        "train (setup)": [[*FLOWDRIVE, *tiny]],
        "predict": [[*FLOWDRIVE, "predict", *w, "--run", "tiny-s0", "--split", "navtest"]],
        "evaluate": [[*FLOWDRIVE, "evaluate", *w, "--run", "tiny-s0", "--split", "navtest",
                      *run]],
        "follow-ups (setup)": [[*FLOWDRIVE, "synth-followups", *w, "--workers", str(workers)],
                               [*FLOWDRIVE, "cache", *w, "--split", "navhard", *run]],
        "evaluate two-stage": [[*FLOWDRIVE, "evaluate", *w, "--agent", "constant-velocity",
                                "--split", "navhard", *run]],
        "report": [[*FLOWDRIVE, "report", *w, "--table", "main", "--name", "scale"]],
    }  # fmt: skip


# What each stage writes, relative to its workspace (a leading "-" subtracts a path inside).
OUTPUTS = {
    "synth": ["raw", "-raw/curation", "-raw/splits/navtrain.toml", "-raw/splits/navtest.toml",
              "-raw/navhard_two_stage", "-raw/splits/navhard.toml"],
    "curate": ["cache/navtrain_all", "cache/navtest_all", "raw/curation"],
    "cache": ["cache/navtrain", "cache/navtest", "-cache/navtrain/metric", "-cache/navtest/metric"],
    "metric cache": ["cache/navtrain/metric", "cache/navtest/metric"],
    "anchors": ["anchors"],
    "fields": ["fields"],
    "train (setup)": ["runs/tiny-s0", "-runs/tiny-s0/predictions", "-runs/tiny-s0/eval"],
    "predict": ["runs/tiny-s0/predictions"],
    "evaluate": ["runs/tiny-s0/eval"],
    "follow-ups (setup)": ["raw/navhard_two_stage", "cache/navhard"],
    "evaluate two-stage": ["runs/constant-velocity"],
    "report": ["reports/scale"],
}  # fmt: skip


def tree_bytes(path: Path) -> int:
    """Apparent size of a file or folder (hard links counted in every folder that holds them)."""
    if path.is_file():
        return path.stat().st_size
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file()) if path.exists() else 0


def stage_disk_mb(ws: Path) -> dict[str, float]:
    """MB each stage wrote into the workspace `ws` (OUTPUTS)."""
    sizes = {}
    for stage, paths in OUTPUTS.items():
        total = sum(-tree_bytes(ws / p[1:]) if p.startswith("-") else tree_bytes(ws / p)
                    for p in paths)  # fmt: skip
        sizes[stage] = total / 2**20
    return sizes


def split_scenes(ws: Path) -> dict[str, int]:
    """Scenes each stage processes, from the manifests the stages wrote."""
    raw = json.loads((ws / "raw" / "manifest.json").read_text())["counts"]
    cached = {s: json.loads(path.read_text())["counts"]["scenes"] if path.exists() else 0
              for s in ("navtrain", "navtest", "navhard")
              for path in [ws / "cache" / s / "manifest.json"]}  # fmt: skip
    world = raw["navtrain"] + raw["navtest"]
    both = cached["navtrain"] + cached["navtest"]
    return {"synth": world, "curate": world, "cache": both, "metric cache": both,
            "anchors": cached["navtrain"], "fields": cached["navtrain"],
            "train (setup)": 64, "predict": cached["navtest"], "evaluate": cached["navtest"],
            "follow-ups (setup)": cached["navhard"], "evaluate two-stage": cached["navhard"],
            "report": cached["navtest"]}  # fmt: skip


def world(workdir: Path, size: int, frames: int) -> tuple[Path, Measure]:
    """The world of ~`size` scenes, generated once; its synth measurement is kept beside it."""
    folder = workdir / f"world-{size}"
    record = folder / "synth_measure.json"
    if record.exists() and (folder / "raw" / "manifest.json").exists():
        return folder, Measure(**json.loads(record.read_text()))
    folder.mkdir(parents=True, exist_ok=True)
    logs = math.ceil(size / (frames - SCENES_PER_LOG_MARGIN))
    measure = measured([*FLOWDRIVE, "synth", "-w", str(folder), "--logs", str(logs),
                        "--frames-per-log", str(frames), "--seed", "0", "--workers", "2"],
                       folder / "synth.log")  # fmt: skip
    record.write_text(json.dumps(asdict(measure)))
    return folder, measure


def run_config(folder: Path, name: str, synth: Measure,
               skip: tuple[str, ...] = ()) -> dict[str, Measure]:
    """Every stage (but `skip`) of one configuration in a fresh workspace over the world's raw/."""
    backend, workers = CONFIGS[name]
    ws = folder / name
    shutil.rmtree(ws, ignore_errors=True)
    ws.mkdir()
    subprocess.run(["cp", "-al", str(folder / "raw"), str(ws / "raw")], check=True)
    results = {"synth": synth}
    for stage, commands in stage_commands(ws, backend, workers).items():
        if stage in skip:
            continue
        total = Measure()
        try:
            for command in commands:
                total.add(measured(command, ws / "scale.log"))
        except CommandFailed as failed:  # the stages measured so far are kept
            print(f"  {name} {stage}: {failed}", flush=True)
            break
        results[stage] = total
        print(f"  {name} {stage}: {total.wall_s:.1f} s wall, {total.cpu_s:.1f} s CPU, "
              f"{total.peak_rss_mb:.0f} MB, load {total.load:.1f}", flush=True)
    return results


def rows_of(size: int, config: str, ws: Path, results: dict[str, Measure]) -> list[dict]:
    scenes, disk = split_scenes(ws), stage_disk_mb(ws)
    return [{"size": size, "config": config, "stage": stage, "scenes": scenes[stage],
             "disk_mb": round(disk[stage], 2),
             "wall_s": round(m.wall_s, 3), "cpu_s": round(m.cpu_s, 3),
             "peak_rss_mb": round(m.peak_rss_mb, 1),
             "wall_ms_per_scene": round(1e3 * m.wall_s / scenes[stage], 2),
             "cpu_ms_per_scene": round(1e3 * m.cpu_s / scenes[stage], 2),
             "load": round(m.load, 2)}
            for stage, m in results.items() if scenes[stage]]  # fmt: skip


def merge_csv(path: Path, rows: list[dict]) -> list[dict]:
    """The CSV's rows with those of the same (size, config) replaced by `rows`; written back."""
    done = {(r["size"], r["config"]) for r in rows}
    old = []
    if path.exists():
        with path.open() as f:
            old = [r for r in csv.DictReader(f) if (int(r["size"]), r["config"]) not in done]
    merged = [*old, *rows]
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(merged)
    return merged


def print_table(rows: list[dict]) -> None:
    print(f"{'stage':<20}{'config':>7}{'scenes':>8}{'wall s':>9}{'CPU s':>9}"
          f"{'wall ms/sc':>11}{'CPU ms/sc':>11}{'peak MB':>9}{'load':>6}")
    for r in sorted(rows, key=lambda r: (STAGES.index(r["stage"]), r["config"], int(r["size"]))):
        print(f"{r['stage']:<20}{r['config']:>7}{int(r['scenes']):>8}{float(r['wall_s']):>9.1f}"
              f"{float(r['cpu_s']):>9.1f}{float(r['wall_ms_per_scene']):>11.1f}"
              f"{float(r['cpu_ms_per_scene']):>11.1f}{float(r['peak_rss_mb']):>9.0f}"
              f"{float(r['load']):>6.1f}")  # fmt: skip


def plot(rows: list[dict], path: Path) -> None:
    """Log-log: CPU ms per scene and peak RSS against the stage's scenes, one line per stage
    and configuration (flat lines = linear time and constant memory)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(18, 6))
    styles = {"w1": "-", "w2": "--", "ray2": ":"}
    colors = plt.get_cmap("tab20")
    panels = (("cpu_ms_per_scene", "CPU ms per scene"), ("wall_ms_per_scene", "wall ms per scene"),
              ("peak_rss_mb", "peak RSS of the process tree (MB)"))
    for ax, (key, label) in zip(axes, panels, strict=True):
        for i, stage in enumerate(STAGES):
            for config, style in styles.items():
                pts = sorted((int(r["scenes"]), float(r[key])) for r in rows
                             if r["stage"] == stage and r["config"] == config)  # fmt: skip
                if pts:
                    ax.plot(*zip(*pts, strict=True), style, marker="o", color=colors(i),
                            label=stage if config == "w2" or len(styles) == 1 else None)
        ax.set(xscale="log", yscale="log", xlabel="scenes processed by the stage", ylabel=label)
        ax.grid(True, which="both", alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()  # one entry per stage
    fig.legend(handles, labels, loc="lower center", ncol=7, fontsize=8,
               title="stage (line: w1 solid, w2 dashed, ray2 dotted)", title_fontsize=8)
    fig.tight_layout(rect=(0, 0.14, 1, 1))  # room for the legend below the panels
    fig.savefig(path, dpi=110)


# NAVSIM's splits (navsim docs/splits.md): scenes of navtrain and navtest.
NAVSIM_SPLITS = {"navtrain": 103_288, "navtest": 12_146}
# The stages a split goes through (synth and curate: a synthetic world of that size).
PROJECTED = {"navtrain": ("synth", "curate", "cache", "metric cache", "anchors", "fields"),
             "navtest": ("synth", "curate", "cache", "metric cache", "predict", "evaluate",
                         "report")}  # fmt: skip
PARALLEL = ("synth", "curate", "cache", "metric cache", "fields", "evaluate",
            "evaluate two-stage")  # stages whose work goes through workers


def marginal_cost(rows: list[dict], stage: str, config: str, key: str) -> float | None:
    """Per-scene cost of `key` (cpu_s, wall_s, disk_mb) without the fixed start-up: the slope
    of a least-squares line through the sizes measured (the mean per scene at one size)."""
    pts = [(float(r["scenes"]), float(r[key])) for r in rows
           if r["stage"] == stage and r["config"] == config and r.get(key) not in (None, "")]
    if not pts:
        return None
    xs, ys = zip(*pts, strict=True)
    if len(set(xs)) < 2:
        return sum(ys) / sum(xs)
    mx, my = sum(xs) / len(xs), sum(ys) / len(ys)
    slope = sum((x - mx) * (y - my) for x, y in pts) / sum((x - mx) ** 2 for x in xs)
    return max(slope, 0.0)


def projection(rows: list[dict], cores: int, efficiency: float, ray: bool) -> list[str]:
    """Markdown rows: hours and GB of each stage on NAVSIM's splits, from the marginal
    per-scene CPU time and disk of the 2-worker runs, spread over `cores` at `efficiency` for
    the parallel stages, times Ray's measured CPU overhead (ray2 against w2 at the same size)."""
    lines = []
    for split, scenes in NAVSIM_SPLITS.items():
        for stage in PROJECTED[split]:
            cpu = marginal_cost(rows, stage, "w2", "cpu_s")
            if cpu is None:
                continue
            cpu_s = scenes * cpu
            if ray and stage in PARALLEL:
                cpu_s *= ray_overhead(rows, stage)
            spread = cores * efficiency if stage in PARALLEL else 1.0
            disk_gb = scenes * (marginal_cost(rows, stage, "w2", "disk_mb") or 0.0) / 1024
            lines.append(f"| {split} | {stage} | {scenes:,} | {cpu_s / 3600:.1f} | "
                         f"{cpu_s / spread / 3600:.2f} | {disk_gb:.1f} |")
    return lines


def ray_overhead(rows: list[dict], stage: str) -> float:
    """CPU time through Ray over the process pool's, both with 2 workers, at the same size."""
    by = {(r["config"], r["size"]): float(r["cpu_s"]) for r in rows if r["stage"] == stage}
    ratios = [by[("ray2", size)] / by[("w2", size)] for config, size in by
              if config == "ray2" and by.get(("w2", size), 0) > 0]
    return sum(ratios) / len(ratios) if ratios else 1.0


def growth_table(rows: list[dict], config: str = "w2") -> list[str]:
    """Markdown: per stage, CPU ms per scene and peak RSS at each size, and their ratios
    largest / smallest size (the targets: time per scene within 1.2x, RSS within 1.3x)."""
    sizes = sorted({int(r["size"]) for r in rows if r["config"] == config})
    head = " | ".join(f"{n} CPU ms/sc | {n} MB" for n in sizes)
    lines = [f"| stage | {head} | CPU/sc ratio | RSS ratio |",
             "|---" * (3 + 2 * len(sizes)) + "|"]
    for stage in STAGES:
        by = {int(r["size"]): r for r in rows if r["stage"] == stage and r["config"] == config}
        if not by:
            continue
        cells = " | ".join(f"{float(by[n]['cpu_ms_per_scene']):.0f} | "
                           f"{float(by[n]['peak_rss_mb']):.0f}" if n in by else "- | -"
                           for n in sizes)  # fmt: skip
        lo, hi = by[min(by)], by[max(by)]
        cpu = float(hi["cpu_ms_per_scene"]) / max(float(lo["cpu_ms_per_scene"]), 1e-9)
        rss = float(hi["peak_rss_mb"]) / max(float(lo["peak_rss_mb"]), 1e-9)
        lines.append(f"| {stage} | {cells} | {cpu:.2f} | {rss:.2f} |")
    return lines


def workers_table(rows: list[dict], size: int) -> list[str]:
    """Markdown: wall and CPU of w1, w2, ray2 at one size; efficiency = wall(w1) / (2 wall(w2));
    Ray's overhead = wall(ray2) / wall(w2) - 1, and the same in CPU time."""
    lines = ["| stage | w1 wall s | w2 wall s | ray2 wall s | w1 CPU s | w2 CPU s | ray2 CPU s "
             "| efficiency (wall) | Ray overhead (wall) | Ray overhead (CPU) |",
             "|---" * 10 + "|"]
    for stage in STAGES:
        by = {r["config"]: r for r in rows if r["stage"] == stage and int(r["size"]) == size}
        if not all(c in by for c in CONFIGS) or stage == "synth":
            continue
        wall = {c: float(by[c]["wall_s"]) for c in CONFIGS}
        cpu = {c: float(by[c]["cpu_s"]) for c in CONFIGS}
        lines.append(f"| {stage} | {wall['w1']:.0f} | {wall['w2']:.0f} | {wall['ray2']:.0f} | "
                     f"{cpu['w1']:.1f} | {cpu['w2']:.1f} | {cpu['ray2']:.1f} | "
                     f"{wall['w1'] / (2 * wall['w2']):.2f} | "
                     f"{wall['ray2'] / wall['w2'] - 1:+.0%} | {cpu['ray2'] / cpu['w2'] - 1:+.0%} |")
    return lines


def print_projection(csv_path: Path, efficiency: float) -> None:
    """The growth, workers and NAVSIM-size tables (markdown) of the CSV."""
    with csv_path.open() as f:
        rows = list(csv.DictReader(f))
    for row in rows:  # rows of a run before disk was measured: from its workspace, if kept
        ws = csv_path.parent / f"world-{row['size']}" / row["config"]
        if not row.get("disk_mb") and ws.exists():
            row["disk_mb"] = f"{stage_disk_mb(ws)[row['stage']]:.2f}"
    print("\n".join(growth_table(rows)))
    for size in sorted({int(r["size"]) for r in rows if r["config"] == "ray2"}):
        print(f"\nworkers at {size} scenes:")
        print("\n".join(workers_table(rows, size)))
    for title, cores, ray in (("2 cores, process pool", 2, False),
                              ("64-core Ray cluster", 64, True)):  # fmt: skip
        print(f"\n{title} (parallel efficiency {efficiency}):\n"
              "| split | stage | scenes | CPU h | wall h | disk GB |\n|---|---|---|---|---|---|")
        print("\n".join(projection(rows, cores, efficiency, ray)))


def main() -> None:
    global NICE
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1000, 4000, 16000])
    parser.add_argument("--workdir", type=Path, default=REPO / "data" / "scale")
    parser.add_argument("--configs", nargs="+", default=list(CONFIGS), choices=list(CONFIGS))
    parser.add_argument("--frames-per-log", type=int, default=60)
    parser.add_argument("--skip", nargs="*", default=[], choices=STAGES[1:],
                        help="Stages not run (the rest must not need them).")
    parser.add_argument("--nice", type=int, default=NICE,
                        help="Niceness of the measured commands (0: ahead of niced work, so "
                             "wall time is the stages' own on a shared machine).")
    parser.add_argument("--project", action="store_true",
                        help="Only print the NAVSIM-size projection from the CSV.")
    parser.add_argument("--efficiency", type=float, default=0.9,
                        help="Parallel efficiency assumed by the projection.")
    args = parser.parse_args()
    NICE = args.nice
    args.workdir.mkdir(parents=True, exist_ok=True)
    csv_path = args.workdir / "scale.csv"
    if args.project:
        print_projection(csv_path, args.efficiency)
        return
    for size in args.sizes:
        folder, synth = world(args.workdir, size, args.frames_per_log)
        print(f"world-{size}: synth {synth.wall_s:.0f} s wall, {synth.cpu_s:.0f} s CPU", flush=True)
        for config in args.configs:
            results = run_config(folder, config, synth, tuple(args.skip))
            rows = merge_csv(csv_path, rows_of(size, config, folder / config, results))
            plot(rows, args.workdir / "scale.png")
    print_table(rows)
    print(f"-> {csv_path}, {args.workdir / 'scale.png'}")


if __name__ == "__main__":
    main()
