"""`flowdrive evaluate` on a two-stage split (one with navsim's `reactive_all_mapping`).

    summary = evaluate_two_stage(workspace, spec, predictions, eval_dir, config)

Work item = one stage-1 group (now, prev and its follow-ups), scored by metrics/two_stage.py.
Outputs beside the run (`eval/`), as the one-stage evaluation:
- `<split>.parquet`: one row per token (our names) + `stage` (1/2), `group` (its now token) and
  `weight` (1 for stage 1, the pseudo-closed-loop weight for stage 2);
- `<split>.csv`: navsim's two-stage layout, `token, valid, <metric>_stage_one (9),
  <metric>_stage_two (9), score`; each row fills its own stage's columns;
- `<split>_summary.csv`: navsim's three summary rows (`extended_pdm_score_stage_one`,
  `_stage_two`, `_combined`; the EPDMS is the combined row's score), kept out of the per-token
  table (DESIGN.md);
- `<split>_groups.parquet`: per group g_now, g_prev and the group score of every column (what
  the report's bootstrap resamples); `<split>_summary.json`; `<split>_weights.png` (endpoints
  against follow-up starts, metrics/two_stage_figure.py).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa

from flowdrive_pipeline import atomic
from flowdrive_pipeline.config import as_params
from flowdrive_pipeline.errors import DataError
from flowdrive_pipeline.manifest import file_hash, stable_hash
from flowdrive_pipeline.metric_cache.cache import MetricCacheStore
from flowdrive_pipeline.metrics.epdms import SCORER_VERSION
from flowdrive_pipeline.metrics.stage import EvaluateConfig, metric_cache_fingerprint
from flowdrive_pipeline.metrics.two_stage import (
    SCORE_COLUMNS,
    GroupScore,
    StageScore,
    aggregate_group,
    pair_comfort,
    score_stage,
    two_stage_summary,
)
from flowdrive_pipeline.metrics.two_stage_figure import plot_weights
from flowdrive_pipeline.navsim.splits import SplitSpec, TwoStageGroup
from flowdrive_pipeline.parallel import check_failure_rate, run_items
from flowdrive_pipeline.pdm.submetrics import METRICS, NAVSIM_COLUMNS
from flowdrive_pipeline.predictions import read_selected_lenient
from flowdrive_pipeline.workspace import Workspace

# bump when the reactive traffic or the aggregation changes; 2: t = 0 overlaps are collisions
# under reactive traffic, as navsim scores them (ScenePrep.from_cache, log_replay=False); 3: an
# IDM agent's path ends one baseline vertex short, as nuPlan's (Rail.idm_path)
TWO_STAGE_VERSION = "3"
Item = tuple[TwoStageGroup, dict[str, np.ndarray], dict[str, str]]


class ScoreGroup:
    """Picklable work function: (group, token -> poses, token -> invalid reason) -> GroupScore."""

    def __init__(self, workspace_root: Path, cache_dir: Path, human_filter: bool) -> None:
        self.workspace_root = Path(workspace_root)
        self.cache_dir = Path(cache_dir)
        self.human_filter = human_filter

    def _score(
        self, token: str, poses: dict, bad: dict, caches: dict, original: bool
    ) -> StageScore:
        from flowdrive_pipeline.navsim.maps import load_map_cached

        if token not in caches:
            return StageScore(token, False, "unknown token (not in this split's metric cache)")
        if token not in poses:
            return StageScore(token, False, bad.get(token, "missing prediction"))
        cache = caches[token]
        map_api = load_map_cached(Workspace.at(self.workspace_root), cache.map_name)
        # navsim pdm_score.py: the human filter only for SceneFrameType.ORIGINAL
        return score_stage(cache, map_api, poses[token], self.human_filter and original)

    def __call__(self, item: Item) -> GroupScore:
        (now, prev, pairs), poses, bad = item
        store = MetricCacheStore(self.cache_dir)
        tokens = [now, prev, *(t for pair in pairs for t in pair)]
        caches = store.load_many([t for t in tokens if t in store.tokens()])
        rows = {t: self._score(t, poses, bad, caches, t in (now, prev)) for t in tokens}
        pair_comfort(rows[now], rows[prev])
        for syn_now, syn_prev in pairs:
            pair_comfort(rows[syn_now], rows[syn_prev])
        for row in rows.values():
            row.states = None  # only EC needs them; keep the result small
        return aggregate_group(
            rows[now], rows[prev], [rows[a] for a, _ in pairs], [rows[b] for _, b in pairs]
        )


def score_two_stage(
    workspace: Workspace, spec: SplitSpec, predictions: Path, config: EvaluateConfig
) -> tuple[list[GroupScore], dict[str, str]]:
    cache_dir = workspace.metric_cache_dir(spec.name)
    if not MetricCacheStore(cache_dir).tokens():
        raise DataError(cache_dir, "no metric cache here: run `flowdrive cache` for this split")
    good, bad = read_selected_lenient(predictions)
    items: list[Item] = []
    for group in spec.reactive_all_mapping or ():
        now, prev, pairs = group
        tokens = {now, prev, *(t for pair in pairs for t in pair)}
        items.append((group, {t: good[t] for t in tokens if t in good},
                      {t: bad[t] for t in tokens if t in bad}))  # fmt: skip
    groups, failures = [], {}
    for outcome in run_items(
        ScoreGroup(workspace.root, cache_dir, config.human_filter),
        items,
        backend=config.backend,
        workers=config.workers or None,
        desc="evaluate two-stage",
        ray_address=config.ray_address or None,
    ):
        if outcome.ok:
            groups.append(outcome.value)
        else:
            failures[outcome.item[0][0]] = outcome.error
    check_failure_rate("evaluate", failures, len(items), config.max_failure_rate)
    groups.sort(key=lambda g: g.now.token)
    return groups, failures


def _rows(groups: list[GroupScore]) -> list[dict]:
    rows = []
    for g in groups:
        stage_rows = [(g.now, 1, 1.0), (g.prev, 1, 1.0)]
        stage_rows += [(r, 2, float(w)) for r, w in zip(g.syn_now, g.weights_now, strict=True)]
        stage_rows += [(r, 2, float(w)) for r, w in zip(g.syn_prev, g.weights_prev, strict=True)]
        for row, stage, weight in stage_rows:
            values = {c: row.value(c) for c in SCORE_COLUMNS}
            ids = {"token": row.token, "valid": row.valid, "reason": row.reason}
            rows.append({**ids, "stage": stage, "group": g.now.token, "weight": weight, **values})
    return rows


def _csv_value(value: float) -> str:
    return "" if np.isnan(value) else repr(float(value))


def write_two_stage_outputs(
    groups: list[GroupScore], summary: dict, eval_dir: Path, split: str
) -> None:
    rows = _rows(groups)
    types = {"token": pa.string(), "valid": pa.bool_(), "reason": pa.string(),
             "stage": pa.int8(), "group": pa.string()}  # fmt: skip
    names = ["token", "valid", "reason", "stage", "group", "weight", *SCORE_COLUMNS]
    table = pa.table({k: pa.array([r[k] for r in rows], types.get(k, pa.float64())) for k in names})
    atomic.write_parquet(eval_dir / f"{split}.parquet", table)
    stage_cols = [f"{NAVSIM_COLUMNS[m]}_stage_{s}" for s in ("one", "two") for m in METRICS]
    header = ",".join(["token", "valid", *stage_cols, "score"])
    lines = [header]
    for r in rows:
        one = [_csv_value(r[m]) if r["stage"] == 1 else "" for m in METRICS]
        two = [_csv_value(r[m]) if r["stage"] == 2 else "" for m in METRICS]
        lines.append(
            ",".join([r["token"], str(bool(r["valid"])), *one, *two, _csv_value(r["epdms"])])
        )
    atomic.write_text(eval_dir / f"{split}.csv", "\n".join(lines) + "\n")
    summary_lines = [header]
    valid = str(summary["num_valid_groups"] > 0)
    for name, one, two, score in (
        ("extended_pdm_score_stage_one", summary["stage_one"], None, summary["epdms_stage_one"]),
        ("extended_pdm_score_stage_two", None, summary["stage_two"], summary["epdms_stage_two"]),
        (
            "extended_pdm_score_combined",
            summary["stage_one"],
            summary["stage_two"],
            summary["epdms"],
        ),
    ):
        cells = [_csv_value(one[m]) if one else "" for m in METRICS]
        cells += [_csv_value(two[m]) if two else "" for m in METRICS]
        summary_lines.append(",".join([name, valid, *cells, _csv_value(score)]))
    atomic.write_text(eval_dir / f"{split}_summary.csv", "\n".join(summary_lines) + "\n")
    group_table = {"group": [g.now.token for g in groups], "prev": [g.prev.token for g in groups]}
    for c in SCORE_COLUMNS:
        group_table[c] = [g.combined[c] for g in groups]
        group_table[f"{c}_stage_one"] = [(g.now.value(c) + g.prev.value(c)) / 2 for g in groups]
        group_table[f"{c}_stage_two"] = [
            (g.stage_two_now[c] + g.stage_two_prev[c]) / 2 for g in groups
        ]
    atomic.write_parquet(eval_dir / f"{split}_groups.parquet", pa.table(group_table))
    atomic.write_text(
        eval_dir / f"{split}_summary.json", json.dumps(summary, indent=2, sort_keys=True) + "\n"
    )


def evaluate_two_stage(
    workspace: Workspace, spec: SplitSpec, predictions: Path, eval_dir: Path, config: EvaluateConfig
) -> dict:
    """Score, aggregate and write; skipped when made from the same inputs and parameters."""
    if not Path(predictions).exists():
        raise DataError(predictions, "predictions file not found")
    cache_dir = workspace.metric_cache_dir(spec.name)
    inputs = {"predictions": file_hash(predictions),
              "metric_cache": metric_cache_fingerprint(cache_dir),
              "mapping": stable_hash(spec.reactive_all_mapping)}  # fmt: skip
    params = {"human_filter": config.human_filter}
    versions = {"two_stage": TWO_STAGE_VERSION, "scorer": SCORER_VERSION}  # both score here
    fingerprint = stable_hash({"inputs": inputs, "params": params, **versions})
    summary_path = eval_dir / f"{spec.name}_summary.json"
    if summary_path.exists() and (eval_dir / f"{spec.name}.parquet").exists():
        previous = json.loads(summary_path.read_text())
        if previous.get("fingerprint") == fingerprint:
            return {**previous, "skipped": True}
    groups, failures = score_two_stage(workspace, spec, predictions, config)
    summary = two_stage_summary(groups)
    rows = _rows(groups)
    summary.update(
        two_stage=True, inputs=inputs, params=as_params(config), fingerprint=fingerprint,
        failures=failures, num_rows=len(rows), num_valid=int(sum(r["valid"] for r in rows)),
        num_invalid=int(sum(not r["valid"] for r in rows)),
        two_stage_version=TWO_STAGE_VERSION, scorer_version=SCORER_VERSION,
    )  # fmt: skip
    write_two_stage_outputs(groups, summary, eval_dir, spec.name)
    plot_weights(eval_dir / f"{spec.name}_weights.png", groups, "plan")
    return summary


def two_stage_split(workspace: Workspace, split: str) -> SplitSpec | None:
    """The split's spec when it is two-stage (has a reactive_all_mapping), else None."""
    from flowdrive_pipeline.navsim.splits import load_split

    try:
        spec = load_split(split, workspace)
    except DataError:
        return None  # a cache without a split manifest is scored one-stage
    return spec if spec.is_two_stage else None


def describe(summary: dict, split: str, eval_dir: Path) -> str:
    """The evaluate command's closing lines for a two-stage split."""
    state = "up to date" if summary.get("skipped") else "scored"
    one, two = summary["stage_one"], summary["stage_two"]
    return (
        f"evaluate {split} (two-stage, {state}): EPDMS {summary['epdms']:.4f} over "
        f"{summary['num_valid_groups']}/{summary['num_groups']} groups -> {eval_dir}\n"
        f"  stage one {summary['epdms_stage_one']:.4f}  stage two {summary['epdms_stage_two']:.4f}"
        + "".join(f"\n  {k.upper()} {one[k]:.3f} / {two[k]:.3f}" for k in METRICS)
    )
