"""Frames where a pedestrian box overlaps a vehicle box, over every log of a workspace.

    .venv/bin/python scripts/pedestrian_overlaps.py data

Prints one line per overlap (log, frame token, both tracks, their ego-frame positions and
velocities) and a count. A generated world should print none: a pedestrian inside a vehicle is
a collision the world's traffic never meant (tests/synth/traffic/test_expert.py checks the
expert world).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from flowdrive_pipeline.navsim.logs import read_log


def log_overlaps(path: Path) -> list[str]:
    lines = []
    for frame in read_log(path):
        a = frame.annotations
        for w, v in a.overlapping("pedestrian", "vehicle"):
            lines.append(
                f"{path.stem} {frame.token} pedestrian {a.track_tokens[w]} at "
                f"{np.round(a.boxes[w, :2], 1)} v {np.round(a.velocity_3d[w, :2], 1)}; vehicle "
                f"{a.track_tokens[v]} at {np.round(a.boxes[v, :2], 1)} v "
                f"{np.round(a.velocity_3d[v, :2], 1)}"
            )
    return lines


def main(workspace: Path) -> int:
    logs = sorted((workspace / "raw" / "navsim_logs").glob("*/*.pkl"))
    found = [line for path in logs for line in log_overlaps(path)]
    print("\n".join(found))
    print(f"{len(found)} pedestrian-vehicle overlaps in {len(logs)} logs of {workspace}")
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main(Path(sys.argv[1] if len(sys.argv) > 1 else "data")))
