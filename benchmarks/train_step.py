"""Training-step and validation time of the current code against an earlier revision, same batches.

    .venv/bin/python benchmarks/train_step.py [--against 1086b68] [--preset tiny]
        [--steps 6] [--repeats 3] [--workspace data] [--split navtrain]

The earlier revision's package is exported with `git archive` into a temporary folder; both
versions then run as subprocesses (one thread each, `OMP_NUM_THREADS=1`), alternately, `--repeats`
times, on the same batches: the preset's batch size, read from `<workspace>/cache/<split>`
and downsampled as a preloaded training split is (random tensors of the same shapes when there is
no cache). Each subprocess builds the model with seed 0, runs one warm-up step and `--steps`
timed training steps (forward, losses, backward, gradient clip, AdamW, scheduler), then one
validation pass over the batches (forward, losses and perception counts, no gradient).

Times are CPU time of the compute thread (`time.thread_time`), which other processes on a
loaded machine inflate far less than wall time; the wall time is printed beside. The summary
takes each version's best repeat (its median step) and prints the ratio, and compares the
first step's losses of both versions (the same seed and batch: equal up to float rounding when a
change is numerically equivalent).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from io import BytesIO
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
BASELINE_REV = "1086b68"  # the revision before the training speed-ups of docs/benchmarks.md
VAL_BATCHES = 4


def export_revision(rev: str, into: Path) -> Path:
    """`git archive <rev> flowdrive_pipeline` unpacked under `into`; returns the folder."""
    try:
        tar = subprocess.run(
            ["git", "-C", str(ROOT), "archive", rev, "flowdrive_pipeline"],
            check=True, capture_output=True,
        ).stdout
    except subprocess.CalledProcessError as exc:
        sys.exit(f"train_step.py: cannot export revision {rev!r}: {exc.stderr.decode().strip()}")
    with tarfile.open(fileobj=BytesIO(tar)) as archive:
        archive.extractall(into, filter="data")
    return into


def cached_batches(workspace: Path, split: str, config, count: int) -> list[dict] | None:
    """`count` batches of the cache, downsampled as a preloaded split, or None without a cache."""
    from flowdrive_pipeline.model import needs_fields
    from flowdrive_pipeline.train.data import Downsampled, collate, resolve_fields
    from flowdrive_pipeline.workspace import Workspace

    ws = Workspace.at(workspace)
    if not (ws.cache_dir(split) / "manifest.json").exists():
        return None
    from flowdrive_pipeline.cache.dataset import CacheDataset

    fields = resolve_fields(ws, split, "auto") if needs_fields(config.model) else None
    p, n = config.model.perception, config.train.batch_size
    data = Downsampled(CacheDataset(ws, split, fields=fields), p.camera_hw, p.lidar_hw)
    step = max(1, len(data) // (n * count))  # spread over the split (rows are ordered by log)
    rows = [(i * step) % len(data) for i in range(n * count)]
    batches = [collate([data[r] for r in rows[i : i + n]]) for i in range(0, len(rows), n)]
    for b in batches:
        b["bev_semantic"] = b["bev_semantic"].long()
    return batches


def random_batches(config, count: int) -> list[dict]:
    """Random tensors of the preset's shapes (benchmarks/train.py `random_batch`)."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from train import random_batch

    torch.manual_seed(0)
    batches = [random_batch(config.model, config.train.batch_size) for _ in range(count)]
    for b in batches:
        b["u_risk"] = torch.rand(b["u_risk"].shape)
        b["u_lane"] = torch.rand(b["u_lane"].shape)
    return batches


def prepare(args: argparse.Namespace, path: Path) -> str:
    """Write the batches, anchors and flow statistics to `path`; returns where they came from."""
    from flowdrive_pipeline.train.config import load_experiment
    from flowdrive_pipeline.train.data import field_statistics
    from flowdrive_pipeline.workspace import EXPERIMENTS_DIR

    config = load_experiment(EXPERIMENTS_DIR / f"{args.preset}.toml")
    count = args.steps + 1 + VAL_BATCHES
    batches = cached_batches(args.workspace, args.split, config, count)
    source = f"cache {args.workspace}/cache/{args.split}"
    if batches is None:
        batches, source = random_batches(config, count), "random tensors (no cache)"
    samples = [{k: v[i] for k, v in batches[0].items() if torch.is_tensor(v)}
               for i in range(config.train.batch_size)]  # fmt: skip
    flow = {}
    if "u_risk" in batches[0]:
        flow = {"field_hw": tuple(batches[0]["u_risk"].shape[1:]), **field_statistics(samples)}
    generator = torch.Generator().manual_seed(0)
    anchors = torch.randn(config.model.planner.num_anchors, 8, 2, generator=generator) * 4.0
    anchors[..., 0] += torch.linspace(2.0, 30.0, 8)
    torch.save({"batches": batches, "anchors": anchors, "flow": flow}, path)
    return source


def worker(preset: str, data_path: Path, steps: int) -> None:
    """Time training steps and one validation pass with the package on sys.path; print JSON."""
    from flowdrive_pipeline.model import build_model
    from flowdrive_pipeline.train import loop
    from flowdrive_pipeline.train.config import load_experiment
    from flowdrive_pipeline.train.data import InMemory
    from flowdrive_pipeline.train.distributed import Distributed

    torch.set_num_threads(1)
    data = torch.load(data_path, weights_only=False)
    config = load_experiment(ROOT / "manifests" / "experiments" / f"{preset}.toml")
    if data["flow"]:
        config.model.flow = dataclasses.replace(config.model.flow, **data["flow"])
    torch.manual_seed(0)
    model = build_model(config.model, data["anchors"])
    optimizer, scheduler = loop.make_optimizer(model, config.train, 1000)
    cpu, wall, first = [], [], {}
    train, val = data["batches"][: steps + 1], data["batches"][steps + 1 :]
    torch.manual_seed(1)
    for i, batch in enumerate(train):
        tic, tic_wall = time.thread_time(), time.perf_counter()
        losses = model.compute_loss(model(batch), batch)
        loop.optimizer_step(model, losses["total"], optimizer, scheduler, config.train.grad_clip)
        if i == 0:  # the warm-up step: its losses are compared between versions
            first = {k: float(v.detach()) for k, v in losses.items()}
            continue
        cpu.append(time.thread_time() - tic)
        wall.append(time.perf_counter() - tic_wall)
    val_set = InMemory(val)
    tic = time.thread_time()
    loop.validation_loss(model, val_set, config.train, Distributed())
    val_cpu = (time.thread_time() - tic) / len(val_set)
    print(json.dumps({"cpu": cpu, "wall": wall, "first": first, "val_cpu_per_sample": val_cpu}))


def run_worker(package_root: Path, args: argparse.Namespace, data_path: Path) -> dict:
    env = {**os.environ, "PYTHONPATH": str(package_root), "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, __file__, "--worker", "--preset", args.preset,
           "--data", str(data_path), "--steps", str(args.steps)]  # fmt: skip
    out = subprocess.run(cmd, env=env, check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def summarise(name: str, repeats: list[dict]) -> dict:
    medians = [statistics.median(r["cpu"]) for r in repeats]
    best = min(range(len(repeats)), key=lambda i: medians[i])
    row = {
        "name": name,
        "step_cpu": medians[best],
        "step_wall": statistics.median(repeats[best]["wall"]),
        "repeats": medians,
        "val_cpu": min(r["val_cpu_per_sample"] for r in repeats),
        "first": repeats[0]["first"],
    }
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--against", default=BASELINE_REV, help="git revision to compare with")
    parser.add_argument("--preset", default="tiny")
    parser.add_argument("--steps", type=int, default=6)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--workspace", type=Path, default=Path("data"))
    parser.add_argument("--split", default="navtrain")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--data", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        worker(args.preset, args.data, args.steps)
        return
    with tempfile.TemporaryDirectory() as tmp:
        data_path = Path(tmp) / "batches.pt"
        source = prepare(args, data_path)
        old_root = export_revision(args.against, Path(tmp) / "old")
        results: dict[str, list[dict]] = {args.against: [], "current": []}
        for _ in range(args.repeats):  # alternate, so both see the same load
            results[args.against].append(run_worker(old_root, args, data_path))
            results["current"].append(run_worker(ROOT, args, data_path))
    old, new = (summarise(k, v) for k, v in results.items())
    print(f"preset {args.preset}, batches from {source}, {args.steps} steps x {args.repeats} "
          "repeats, one thread; CPU time of the compute thread (wall beside)")  # fmt: skip
    print(f"{'version':<10}{'step CPU s':>12}{'step wall s':>13}{'val CPU ms/sample':>19}"
          "   repeats (median step CPU s)")
    for r in (old, new):
        runs = ", ".join(f"{m:.3f}" for m in r["repeats"])
        print(f"{r['name']:<10}{r['step_cpu']:>12.3f}{r['step_wall']:>13.3f}"
              f"{r['val_cpu'] * 1e3:>19.1f}   {runs}")
    step_ratio, val_ratio = old["step_cpu"] / new["step_cpu"], old["val_cpu"] / new["val_cpu"]
    print(f"ratio {args.against} / current: training step {step_ratio:.2f}x, "
          f"validation {val_ratio:.2f}x")
    diffs = {k: abs(new["first"][k] - v) / max(abs(v), 1e-12)
             for k, v in old["first"].items() if k in new["first"]}  # fmt: skip
    worst = max(diffs, key=diffs.get)
    print(f"first-step losses: largest relative difference {diffs[worst]:.1e} ({worst}); "
          f"total {old['first']['total']:.6g} vs {new['first']['total']:.6g}")


if __name__ == "__main__":
    main()
