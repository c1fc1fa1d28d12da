"""Training / inference throughput, parameters and FLOPs per preset, and the data loader's rate.

    .venv/bin/python benchmarks/train.py [--presets tiny,transfuser,ego-mlp,paper-r34]
        [--steps 5] [--batch 8] [--workspace data] [--split navtrain]

Samples/s on this CPU for a training step (forward + backward + AdamW) and for inference
(`predict`, the full DDIM chain); paper-r34 runs inference only, batch 1. The ratio column
compares each preset with the ego-status MLP baseline. The data loader is timed on the cache
when `data/cache/<split>` exists, else on synthetic in-memory samples, with the time of an
in-memory batch of the same shapes beside it.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch

from flowdrive_pipeline.model import build_model, needs_anchors
from flowdrive_pipeline.model.profile import count_parameters, example_batch, flops_per_sample
from flowdrive_pipeline.train.config import load_experiment
from flowdrive_pipeline.train.data import collate
from flowdrive_pipeline.workspace import EXPERIMENTS_DIR, Workspace


def random_batch(cfg, batch: int) -> dict:
    b = example_batch(cfg, batch)
    g = torch.Generator().manual_seed(0)
    b["camera"] = torch.randint(0, 256, b["camera"].shape, generator=g, dtype=torch.uint8)
    b["lidar_bev"] = torch.rand(b["lidar_bev"].shape, generator=g)
    b["trajectory"][..., 0] = torch.arange(1, 9) * 2.0
    b["agent_labels"][:, :3] = True
    return b


def rate(fn, steps: int, batch: int) -> float:
    fn()  # warm-up
    tic = time.perf_counter()
    for _ in range(steps):
        fn()
    return steps * batch / (time.perf_counter() - tic)


def bench_preset(name: str, steps: int, batch: int) -> dict:
    config = load_experiment(EXPERIMENTS_DIR / f"{name}.toml")
    cfg = config.model
    anchors = torch.randn(cfg.planner.num_anchors, 8, 2) if needs_anchors(cfg) else None
    model = build_model(cfg, anchors)
    heavy = name == "paper-r34"
    b = random_batch(cfg, 1 if heavy else batch)
    n = len(b["token"])
    row = {
        "preset": name,
        "params_m": count_parameters(model) / 1e6,
        "gflops_infer": flops_per_sample(model, b) / 1e9,
    }
    model.eval()
    row["infer"] = rate(lambda: model.predict(b), 1 if heavy else steps, n)
    if heavy:
        row["gflops_train"], row["train"] = float("nan"), float("nan")
        return row
    row["gflops_train"] = flops_per_sample(model, b, train=True) / 1e9
    model.train()
    optimizer = torch.optim.AdamW(model.parameters(), lr=1e-4)

    def step() -> None:
        loss = model.compute_loss(model(b), b)["total"]
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()

    row["train"] = rate(step, steps, n)
    return row


def bench_loader(workspace: Path, split: str, batch: int, batches: int) -> tuple[str, float, float]:
    """(source, cache samples/s, in-memory samples/s)."""
    ws = Workspace.at(workspace)
    memory = [
        {
            k: v[i] if torch.is_tensor(v) else v[i]
            for k, v in random_batch(
                load_experiment(EXPERIMENTS_DIR / "tiny.toml").model, 1
            ).items()
        }
        for i in range(1)
    ] * batch
    mem_rate = rate(lambda: collate(memory), batches, batch)
    if not (ws.cache_dir(split) / "manifest.json").exists():
        return "synthetic (no cache)", mem_rate, mem_rate
    from flowdrive_pipeline.cache.dataset import CacheDataset

    ds = CacheDataset(ws, split)
    n = min(len(ds), batch * batches)
    tic = time.perf_counter()
    for start in range(0, n, batch):
        collate([ds[i] for i in range(start, min(n, start + batch))])
    return f"cache {split} ({len(ds)} rows)", n / (time.perf_counter() - tic), mem_rate


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--presets", default="ego-mlp,tiny,transfuser,paper-r34")
    parser.add_argument("--steps", type=int, default=5)
    parser.add_argument("--batch", type=int, default=8)
    parser.add_argument("--workspace", type=Path, default=Path("data"))
    parser.add_argument("--split", default="navtrain")
    args = parser.parse_args()
    torch.manual_seed(0)
    rows = [bench_preset(p, args.steps, args.batch) for p in args.presets.split(",")]
    base = next((r for r in rows if r["preset"] == "ego-mlp"), rows[0])
    print(f"threads={torch.get_num_threads()} batch={args.batch} (paper-r34: 1), CPU")
    print(
        f"{'preset':<12}{'params M':>10}{'GFLOP inf':>11}{'GFLOP trn':>11}"
        f"{'train /s':>10}{'infer /s':>10}{'train vs ego-mlp':>18}{'infer vs ego-mlp':>18}"
    )
    for r in rows:
        print(
            f"{r['preset']:<12}{r['params_m']:>10.2f}{r['gflops_infer']:>11.3f}"
            f"{r['gflops_train']:>11.3f}{r['train']:>10.1f}{r['infer']:>10.1f}"
            f"{r['train'] / base['train']:>18.4f}{r['infer'] / base['infer']:>18.4f}"
        )
    source, loader_rate, mem_rate = bench_loader(args.workspace, args.split, args.batch, 4)
    print(
        f"data loader: {source}: {loader_rate:.1f} samples/s; in-memory collate "
        f"{mem_rate:.1f} samples/s; ratio {loader_rate / mem_rate:.3f}"
    )


if __name__ == "__main__":
    main()
