"""How much per-agent information the stored U_risk target keeps (FlowDrive eq. 2), per setting.

For each (sigma, sigma unit, grid resolution, risk_scale, grid extent) it builds
u_risk = min(U_risk / risk_scale, 1) for the cached navtrain scenes of a workspace and prints
  saturated   fraction of grid cells at the bound 1 (no information left there)
  ahead_sat   the same over the driving corridor ahead (0 < x < 40 m, |y| < 6 m)
  near_var    variance of u_risk over cells within 5 m of an agent (how much the target still
              varies where the planner must tell agents apart; 0 when flat at the bound)
  reach       fraction of the K-Means anchors' 4 s end points inside the grid
against the current defaults (sigma 10 m, 1 m cells, scale 2, x in [-32, 32] m) as the baseline,
measured in the same run.

.venv/bin/python benchmarks/risk_target_saturation.py [--workspace data] [--scenes 200]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from flowdrive_pipeline.fields.potentials import FieldGrid, risk_potential_field
from flowdrive_pipeline.fields.scene_fields import risk_agents
from flowdrive_pipeline.fields.stage import cached_scenes
from flowdrive_pipeline.workspace import Workspace

# (label, sigma, unit, resolution, risk_scale, x_min, x_max)
SETTINGS = [
    ("default: 10 m, 1 m cells, scale 2, x -32..32", 10.0, "m", 1.0, 2.0, -32.0, 32.0),
    ("10 m, scale 2, x -8..56", 10.0, "m", 1.0, 2.0, -8.0, 56.0),
    ("10 m, scale 8, x -8..56", 10.0, "m", 1.0, 8.0, -8.0, 56.0),
    ("5 m, scale 4, x -8..56", 5.0, "m", 1.0, 4.0, -8.0, 56.0),
    ("10 cells of 0.25 m (2.5 m), scale 2, x -8..56", 10.0, "cells", 0.25, 2.0, -8.0, 56.0),
    ("10 cells of 0.25 m (2.5 m), scale 1, x -8..56", 10.0, "cells", 0.25, 1.0, -8.0, 56.0),
    ("10 cells of 0.5 m (5 m), scale 2, x -8..56", 10.0, "cells", 0.5, 2.0, -8.0, 56.0),
    ("20 cells of 0.25 m (5 m), scale 2, x -8..56", 20.0, "cells", 0.25, 2.0, -8.0, 56.0),
    ("40 cells of 0.25 m (10 m), scale 4, x -8..56", 40.0, "cells", 0.25, 4.0, -8.0, 56.0),
    ("10 cells of 0.25 m (2.5 m), scale 0.5, x -8..56", 10.0, "cells", 0.25, 0.5, -8.0, 56.0),
    ("2.5 m, scale 1, x -32..32", 2.5, "m", 1.0, 1.0, -32.0, 32.0),
]


def measure(scenes: list, setting: tuple, anchor_ends: np.ndarray) -> dict[str, float]:
    _, sigma, unit, res, scale, x_min, x_max = setting
    grid = FieldGrid(x_min, x_max, -32.0, 32.0, 1.0)  # statistics on a common 1 m grid
    sigma_m = sigma * (res if unit == "cells" else 1.0)
    cells = grid.centres()  # (Hf, Wf, 2)
    ahead = (cells[..., 0] > 0) & (cells[..., 0] < 40) & (np.abs(cells[..., 1]) < 6)
    sat, ahead_sat, near_var = [], [], []
    for scene in scenes:
        agents = risk_agents(scene.current.annotations)
        u = np.minimum(risk_potential_field(cells, agents, sigma_m, 1.0) / scale, 1.0)
        sat.append(float((u >= 1.0).mean()))
        ahead_sat.append(float((u[ahead] >= 1.0).mean()))
        if len(agents):
            d = np.linalg.norm(cells[..., None, :] - agents, axis=-1).min(-1)  # (Hf, Wf)
            near = d < 5.0
            if near.any():
                near_var.append(float(u[near].var()))
    inside = ((anchor_ends[:, 0] >= x_min) & (anchor_ends[:, 0] < x_max)).mean()
    return {"saturated": np.mean(sat), "ahead_sat": np.mean(ahead_sat),
            "near_var": np.mean(near_var) if near_var else 0.0, "reach": float(inside)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workspace", type=Path, default=Path("data"))
    parser.add_argument("--scenes", type=int, default=200)
    args = parser.parse_args()
    ws = Workspace.at(args.workspace)
    scenes = cached_scenes(ws, "navtrain")
    scenes = scenes[:: max(1, len(scenes) // args.scenes)][: args.scenes]
    anchor_ends = np.load(ws.anchors_dir(20) / "anchors.npy")[:, -1]  # (K, 2)
    agents = [len(risk_agents(s.current.annotations)) for s in scenes]
    print(f"{len(scenes)} navtrain scenes, {np.mean(agents):.1f} annotated objects on average")
    base = None
    print(f"{'setting':48s} {'saturated':>9s} {'ahead':>7s} {'near_var':>9s} {'ratio':>6s} "
          f"{'reach':>6s}")
    for setting in SETTINGS:
        m = measure(scenes, setting, anchor_ends)
        base = base or m
        ratio = m["near_var"] / max(base["near_var"], 1e-12)
        print(f"{setting[0]:48s} {m['saturated']:9.3f} {m['ahead_sat']:7.3f} "
              f"{m['near_var']:9.4f} {ratio:6.2f} {m['reach']:6.2f}")


if __name__ == "__main__":
    main()
