"""The qualitative grid: the same test scenes for FlowDrive (the ablation's reference row) and
its all-modules-off variant, as the paper's figures: the learned risk field behind, every mode
(thin, shaded by score), the selected plan (thick) and the human trajectory (dashed).

Scenes are those where one row beats the other most (half each way, one per log), so the grid
shows where the modules matter; the first seed of each row is drawn.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pyarrow.parquet as pq  # noqa: E402

from flowdrive_pipeline import atomic  # noqa: E402
from flowdrive_pipeline.errors import DataError  # noqa: E402
from flowdrive_pipeline.report.sources import load_scores  # noqa: E402
from flowdrive_pipeline.report.tables import TableRow, TableSpec  # noqa: E402
from flowdrive_pipeline.workspace import Workspace  # noqa: E402


def all_off_row(spec: TableSpec) -> TableRow | None:
    """The row with every module column ✗ (else the last row)."""
    off = [r for r in spec.rows if r.extra and all(v == "✗" for v in r.extra.values())]
    return off[0] if off else (spec.rows[-1] if spec.rows else None)


def modes_of(path: Path) -> dict[str, tuple[np.ndarray, np.ndarray, int]]:
    """token -> (poses (M, 8, 3), scores (M,), selected index) from a predictions parquet."""
    table = pq.read_table(path, columns=["token", "mode", "score", "selected", "poses"])
    tokens = np.asarray(table.column("token").to_pylist())
    poses = np.asarray(table.column("poses").to_pylist(), np.float32).reshape(-1, 8, 3)
    scores = table.column("score").to_numpy().astype(np.float32)
    selected = table.column("selected").to_numpy(zero_copy_only=False).astype(bool)
    out = {}
    for token in np.unique(tokens):
        rows = np.flatnonzero(tokens == token)
        out[str(token)] = (poses[rows], scores[rows], int(np.argmax(selected[rows])))
    return out


def pick_scenes(ws: Workspace, split: str, runs: list[str], count: int) -> list[str]:
    """Half the scenes where A beats B most, half where B beats A most, one per log."""
    a, b = (load_scores("eval", ws, run, split) for run in runs)
    if a is None or b is None:
        return []
    common, ia, ib = np.intersect1d(a.tokens, b.tokens, return_indices=True)
    gap = np.nan_to_num(a.values["epdms"][ia] - b.values["epdms"][ib], nan=0.0)
    scenes = pq.read_table(ws.cache_dir(split) / "scenes.parquet", columns=["token", "log_name"])
    log_of = dict(zip(scenes.column("token").to_pylist(), scenes.column("log_name").to_pylist(),
                      strict=True))  # fmt: skip
    picked: list[str] = []
    for sign, wanted in ((-1, (count + 1) // 2), (1, count // 2)):  # A better, then B better
        order = [str(common[i]) for i in np.lexsort((common, sign * gap)) if sign * gap[i] < 0]
        logs = {log_of.get(t) for t in picked}
        fresh = [t for t in order if log_of.get(t) not in logs]
        first = list(dict.fromkeys(log_of.get(t) for t in fresh))  # best scene of each new log
        by_log = [next(t for t in fresh if log_of.get(t) == log) for log in first]
        rest = [t for t in order if t not in by_log]  # then the next best of any log
        picked += (by_log + rest)[:wanted]
    return picked


def _epdms_by_token(ws: Workspace, run: str, split: str) -> dict[str, float]:
    loaded = load_scores("eval", ws, run, split)
    if loaded is None:
        return {}
    return dict(zip(loaded.tokens.tolist(), loaded.values["epdms"].tolist(), strict=True))


def _risk_background(ws: Workspace, run: str, split: str, token: str):
    """(u_risk (Hf, Wf), extent) of the run's fields for this scene, or None."""
    import tomllib

    from flowdrive_pipeline.cache.dataset import CacheDataset
    from flowdrive_pipeline.train.data import fields_grid, matching_fields

    config = ws.run_dir(run) / "config.toml"
    train = tomllib.loads(config.read_text()).get("train", {}) if config.exists() else {}
    fields = train.get("fields")
    if not fields or fields == "auto":
        return None
    try:
        param_id = matching_fields(ws, split, fields)
        dataset = CacheDataset(ws, split, fields=param_id)
        grid = fields_grid(ws, param_id)
    except DataError:
        return None
    rows = [dataset.tokens_all[r] for r in dataset.rows]
    if token not in rows:
        return None
    sample = dataset[rows.index(token)]
    extent = tuple(float(grid[k]) for k in ("x_min", "x_max", "y_min", "y_max"))
    return sample["u_risk"].numpy(), sample["trajectory"].numpy(), extent


def _panel(ax, modes, background, title: str) -> None:
    poses, scores, chosen = modes
    if background is not None:
        risk, gt, (x0, x1, y0, y1) = background
        # field rows run along x (forward), columns along y; show x up, y to the left
        ax.imshow(risk, origin="lower", extent=(y0, y1, x0, x1), cmap="magma", alpha=0.8)
        ax.plot(gt[:, 1], gt[:, 0], color="cyan", ls="--", lw=1.4, label="human", zorder=3)
    weights = (scores - scores.min()) / (np.ptp(scores) + 1e-9)
    for pose, w in zip(poses, weights, strict=True):
        ax.plot(pose[:, 1], pose[:, 0], color=plt.cm.Blues(0.3 + 0.7 * w), lw=0.7)
    ax.plot(poses[chosen, :, 1], poses[chosen, :, 0], color="lime", lw=2.2, label="selected")
    ax.set_xlim(20, -20)  # y to the left, as seen from the ego
    ax.set_ylim(-5, 45)
    ax.set_title(title, fontsize=7)
    ax.tick_params(labelsize=6)


def plot_qualitative(ws: Workspace, spec: TableSpec, seeds: list[int], path: Path,
                     count: int = 4) -> str:  # fmt: skip
    """Write the grid; returns the path or why it was not drawn."""
    reference = next((r for r in spec.rows if r.run == spec.reference), None)
    off = all_off_row(spec)
    if reference is None or off is None:
        return "not drawn: the ablation table needs a reference row and an all-off row"
    runs = [reference.runs(seeds)[0], off.runs(seeds)[0]]
    predictions = [ws.run(r).predictions(spec.split) for r in runs]
    absent = [str(p) for p in predictions if not p.exists()]
    if absent:
        return f"not drawn: missing {', '.join(absent)}"
    tokens = pick_scenes(ws, spec.split, runs, count)
    modes = [modes_of(p) for p in predictions]
    scores = [_epdms_by_token(ws, run, spec.split) for run in runs]
    if not tokens:
        return "not drawn: no scene where the two rows differ"
    fig, axes = plt.subplots(2, len(tokens), figsize=(2.8 * len(tokens), 6.4), squeeze=False,
                             gridspec_kw={"hspace": 0.45})  # fmt: skip
    for j, token in enumerate(tokens):
        for i, label in enumerate((reference.label, off.label)):
            background = _risk_background(ws, runs[0], spec.split, token)
            epdms = scores[i].get(token, float("nan"))
            _panel(axes[i, j], modes[i][token], background,
                   f"{label}\n{token[:10]}  EPDMS {100 * epdms:.0f}")  # fmt: skip
    axes[0, 0].legend(fontsize=6, loc="lower left")
    fig.suptitle(f"{runs[0]} (top) vs {runs[1]} (bottom): modes, selected plan, U_risk",
                 fontsize=8)  # fmt: skip
    with atomic.atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, format="png", bbox_inches="tight")
    plt.close(fig)
    return str(path)
