"""Is the second DDIM step on-distribution? Plan error of a trained run per inference variant.

On the held-out part of navtrain (the validation rows of `flowdrive train`, never navtest) it
predicts with the run's checkpoint under
  anchor     later steps add the offsets to the refined anchor (the default)
  previous   later steps add them to the previous step's x0 (`later_step_base = "previous"`)
  one-step   a single DDIM step from t_start (no second step at all)
and prints the selected plan's ADE / FDE and the best mode's ADE (m), with ratios against
"anchor", measured in the same run.

.venv/bin/python benchmarks/ddim_later_step.py --run tiny-s0
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import torch
from torch.utils.data import DataLoader

from flowdrive_pipeline.cache.dataset import CacheDataset
from flowdrive_pipeline.model.diffusion import start_noise
from flowdrive_pipeline.predict.stage import load_trained_model
from flowdrive_pipeline.train.data import collate, split_held_out
from flowdrive_pipeline.workspace import Workspace

VARIANTS = {"anchor": {"later_step_base": "anchor"}, "previous": {"later_step_base": "previous"},
            "one-step": {"infer_steps": 1}}


def errors(model: torch.nn.Module, loader: DataLoader) -> tuple[float, float, float]:
    noise = start_noise(model.cfg.planner.num_anchors, 0)
    ade, fde, best = [], [], []
    for batch in loader:
        out = model.predict(batch, noise)
        gt = batch["trajectory"][..., :2].unsqueeze(1)  # (B, 1, 8, 2)
        dist = (out["poses"][..., :2] - gt).norm(dim=-1)  # (B, K, 8)
        chosen = out["scores"].argmax(1)
        rows = torch.arange(len(chosen))
        ade.append(dist.mean(-1)[rows, chosen])
        fde.append(dist[rows, chosen, -1])
        best.append(dist.mean(-1).min(1).values)
    return tuple(float(torch.cat(x).mean()) for x in (ade, fde, best))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", required=True)
    parser.add_argument("--workspace", type=Path, default=Path("data"))
    args = parser.parse_args()
    ws = Workspace.at(args.workspace)
    model, config = load_trained_model(ws.run_dir(args.run) / "checkpoints" / "last.pt",
                                       torch.device("cpu"))
    fields = config.train.fields if config.model.flow.enabled else None
    _, val = split_held_out(CacheDataset(ws, config.train.train_split, fields=fields),
                            config.train.val_fraction)
    loader = DataLoader(val, batch_size=16, collate_fn=collate)
    planner = model.cfg.planner
    base = None
    print(f"{args.run}: {len(val)} held-out navtrain scenes")
    for name, change in VARIANTS.items():
        model.cfg.planner = dataclasses.replace(planner, **change)
        ade, fde, best = errors(model, loader)
        base = base or (ade, fde, best)
        print(f"{name:9s} ADE {ade:.3f} ({ade / base[0]:.2f}x)  FDE {fde:.3f} "
              f"({fde / base[1]:.2f}x)  best-of-K ADE {best:.3f} ({best / base[2]:.2f}x)")
    model.cfg.planner = planner


if __name__ == "__main__":
    main()
