"""The evaluate stage: predictions parquet + a split's metric cache -> eval/<split>.{parquet,csv}
and eval/<split>_summary.json (DESIGN.md "Evaluation parquet").

Where results go (`results_location`): beside the run that made the predictions
(`runs/<run>/predictions/<name>.parquet` -> `runs/<run>/eval/`), else under
`<workspace>/eval/<name>-<hash of the predictions path>/`, or in `--out`. Files are named after
the split, or `<name>-<split>` when the predictions file is not named after the split, so two
predictions files of one folder never overwrite each other's results; a folder that holds
another predictions file's results for the same name is refused. `eval/manifest.json` records
every result set of the folder (its fingerprint decides whether a rerun is needed).

Work item = the tokens of one log (EC pairs each frame with its predecessor in the same log),
scored with one batched simulation per item. navsim's `run_pdm_score_one_stage.py` keeps a
failed agent as a NaN row with valid=False; we do the same and also name the reason.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa

from flowdrive_pipeline import atomic
from flowdrive_pipeline.config import as_params
from flowdrive_pipeline.errors import DataError
from flowdrive_pipeline.locking import store_lock
from flowdrive_pipeline.manifest import Manifest, file_hash, read_manifest, stable_hash
from flowdrive_pipeline.metric_cache.cache import MetricCacheStore
from flowdrive_pipeline.metrics.epdms import (
    SCORER_VERSION,
    epdms,
    extended_comfort_scenes,
    score_scenes,
)
from flowdrive_pipeline.pdm.submetrics import (
    METRICS,
    NAVSIM_COLUMNS,
    SCORE,
    SCORE_NAVSIM_COLUMN,
    SCORED,
)
from flowdrive_pipeline.predictions import check_parquet, read_selected_lenient
from flowdrive_pipeline.runner import RunnerConfig

COLUMNS = ("token", "valid", "reason", *SCORED)


@dataclass
class EvaluateConfig(RunnerConfig):
    """Defaults: stages/evaluate.toml [params] (runner fields: runner.RunnerConfig)."""

    max_failure_rate: float = 0.05  # scoring errors (not invalid predictions) tolerated
    human_filter: bool = True  # navsim pdm_scorer.yaml human_penalty_filter

    def validate(self) -> None:
        self.validate_runner("evaluate")


class ScoreLog:
    """Picklable work function: (tokens of one log, token -> poses) -> per-token result rows."""

    def __init__(self, cache_dir: Path, human_filter: bool) -> None:
        self.cache_dir = Path(cache_dir)
        self.human_filter = human_filter

    def __call__(self, item: tuple[list[str], dict[str, np.ndarray]]) -> list[dict]:
        tokens, poses = item
        tokens = [t for t in tokens if t in poses]
        if not tokens:
            return []
        loaded = MetricCacheStore(self.cache_dir).load_many(tokens)
        caches = [loaded[t] for t in tokens]
        scores = score_scenes(caches, [poses[t][None] for t in tokens], self.human_filter)
        # every metric as (S, 1): the log's scenes x their one trajectory, EC and EPDMS at once
        metrics = {k: np.stack([s.metrics[k] for s in scores]).astype(np.float64)
                   for k in scores[0].metrics}
        selected = {t: s.states[0] for t, s in zip(tokens, scores, strict=True)}
        metrics["ec"] = extended_comfort_scenes(
            np.stack([s.states for s in scores]),
            [selected.get(c.previous_token or "") for c in caches],
        )
        total = epdms(metrics)
        rows = []
        for i, token in enumerate(tokens):
            row = {"token": token, "valid": True, "reason": ""}
            row.update({k: float(metrics[k][i, 0]) for k in METRICS})
            row[SCORE] = float(total[i, 0])
            rows.append(row)
        return rows


def _invalid_row(token: str, reason: str) -> dict:
    row = {"token": token, "valid": False, "reason": reason}
    row.update({k: float("nan") for k in SCORED})
    return row


def _work_items(
    store: MetricCacheStore, poses: dict[str, np.ndarray]
) -> list[tuple[list[str], dict]]:
    by_log: dict[str, list[str]] = {}
    for token, log in sorted(store.log_names().items()):
        by_log.setdefault(log, []).append(token)
    return [
        (tokens, {t: poses[t] for t in tokens if t in poses})
        for tokens in by_log.values()
        if any(t in poses for t in tokens)
    ]


def score_predictions(
    cache_dir: Path, predictions: Path, config: EvaluateConfig
) -> tuple[list[dict], dict]:
    """All rows (valid and invalid) and the per-item scoring failures."""
    store = MetricCacheStore(cache_dir)
    cached = store.tokens()
    if not cached:
        raise DataError(
            cache_dir, "no metric cache here: run `flowdrive cache` for this split first"
        )
    good, bad = read_selected_lenient(predictions)
    rows = [
        _invalid_row(t, "unknown token (not in this split's metric cache)")
        for t in sorted(set(good) | set(bad))
        if t not in cached
    ]
    rows += [_invalid_row(t, bad[t]) for t in sorted(bad) if t in cached]
    rows += [_invalid_row(t, "missing prediction") for t in sorted(cached - set(good) - set(bad))]
    failures: dict[str, str] = {}
    items = _work_items(store, {t: p for t, p in good.items() if t in cached})
    for outcome in config.run(ScoreLog(cache_dir, config.human_filter), items, "evaluate"):
        if outcome.ok:
            rows.extend(outcome.value)
        else:
            for token in outcome.item[1]:
                failures[token] = outcome.error
                rows.append(_invalid_row(token, f"scoring failed: {outcome.error}"))
    config.check_failures("evaluate", failures, len(cached))
    rows.sort(key=lambda r: r["token"])
    return rows, failures


def summarise(rows: list[dict]) -> dict:
    """Means of every metric over valid rows (navsim's average_all_frames skips NaN), counts."""
    valid = [r for r in rows if r["valid"]]
    means = {k: _nanmean([r[k] for r in valid]) for k in SCORED}
    total = len(rows)
    return {
        "epdms": means["epdms"],
        # invalid rows counted as 0, the stricter number for comparing agents
        "epdms_invalid_as_zero": float(sum(r["epdms"] for r in valid) / total)
        if total
        else float("nan"),
        "means": means,
        "num_rows": total,
        "num_valid": len(valid),
        "num_invalid": total - len(valid),
        "num_with_ec": int(sum(not np.isnan(r["ec"]) for r in valid)),
        "invalid_reasons": _reason_counts(rows),
    }


def _nanmean(values: list[float]) -> float:
    finite = [v for v in values if not np.isnan(v)]
    return float(np.mean(finite)) if finite else float("nan")


def _reason_counts(rows: list[dict]) -> dict[str, int]:
    counts: dict[str, int] = {}
    for r in rows:
        if not r["valid"]:
            key = r["reason"].split(":")[0]
            counts[key] = counts.get(key, 0) + 1
    return counts


def results_location(workspace_root: Path, split: str, predictions: Path,
                     out: Path | None = None) -> tuple[Path, str]:
    """(folder, file name base) of the results of scoring `predictions` on `split`."""
    predictions = Path(predictions)
    base = split if predictions.stem == split else f"{predictions.stem}-{split}"
    if out is not None:
        return Path(out), base
    runs = (Path(workspace_root) / "runs").resolve()
    resolved = predictions.resolve()
    if resolved.parent.name == "predictions" and resolved.parent.parent.parent == runs:
        return predictions.parent.parent / "eval", base
    tag = stable_hash(str(resolved), 8)
    return Path(workspace_root) / "eval" / f"{predictions.stem}-{tag}", split


def write_outputs(rows: list[dict], summary: dict, eval_dir: Path, split: str) -> None:
    """eval/<split>.parquet (our names), eval/<split>.csv (navsim's), eval/<split>_summary.json."""
    columns = {name: [r[name] for r in rows] for name in COLUMNS}
    types = {"token": pa.string(), "valid": pa.bool_(), "reason": pa.string()}
    table = pa.table({k: pa.array(v, types.get(k, pa.float64())) for k, v in columns.items()})
    atomic.write_parquet(eval_dir / f"{split}.parquet", table)
    # navsim's one-stage columns (§5); its unnamed index column and summary row are left out
    header = ["token", "valid", *(NAVSIM_COLUMNS[m] for m in METRICS), SCORE_NAVSIM_COLUMN]
    lines = [",".join(header)]
    for r in rows:
        values = [r["token"], str(bool(r["valid"]))]
        values += ["" if np.isnan(r[m]) else repr(float(r[m])) for m in SCORED]
        lines.append(",".join(values))
    atomic.write_text(eval_dir / f"{split}.csv", "\n".join(lines) + "\n")
    atomic.write_text(
        eval_dir / f"{split}_summary.json", json.dumps(summary, indent=2, sort_keys=True) + "\n"
    )



def metric_cache_fingerprint(cache_dir: Path) -> str:
    """The cache stage's manifest fingerprint, else a stamp of the shard files."""
    manifest = (
        read_manifest(cache_dir.parent) if (cache_dir.parent / "manifest.json").exists() else None
    )
    if manifest is not None:
        return manifest.fingerprint
    shards = sorted(cache_dir.glob("shard-*.npz")) if cache_dir.exists() else []
    return stable_hash([(p.name, p.stat().st_size, p.stat().st_mtime_ns) for p in shards])


def run_evaluate(
    cache_dir: Path, predictions: Path, eval_dir: Path, split: str, config: EvaluateConfig,
    base: str | None = None,
) -> dict:
    """Score `predictions` against the cache and write the three outputs, named `base`
    (default: the split); returns the summary.

    Skipped (the existing summary returned, with "skipped": true) when the folder's manifest
    says these outputs were made from the same predictions, metric cache, parameters and scorer
    version without scoring failures. Results of another predictions file under the same name
    are never overwritten (DataError).
    """
    base = base or split
    if not Path(predictions).exists():
        raise DataError(predictions, "predictions file not found")
    check_parquet(Path(predictions))  # before any results folder is made for it
    inputs = {"predictions": file_hash(predictions),
              "metric_cache": metric_cache_fingerprint(cache_dir)}
    params = {k: v for k, v in as_params(config).items() if k == "human_filter"}
    fingerprint = stable_hash({"inputs": inputs, "params": params, "scorer": SCORER_VERSION})
    source = str(Path(predictions).resolve())
    relative = os.path.relpath(source, Path(eval_dir).resolve())
    previous = _manifest_entry(eval_dir, base)
    if previous and not _same_source(previous, source, relative, inputs["predictions"]):
        raise DataError(eval_dir / f"{base}.parquet",
                        f"holds the results of {previous['source']}; not overwriting them "
                        f"with those of {source} (give another --out)")
    summary_path = eval_dir / f"{base}_summary.json"
    if (previous and previous.get("fingerprint") == fingerprint and not previous.get("failed")
            and summary_path.exists() and (eval_dir / f"{base}.parquet").exists()):
        return {**json.loads(summary_path.read_text()), "skipped": True}
    with store_lock(eval_dir, f"evaluate {base}"):
        rows, failures = score_predictions(cache_dir, predictions, config)
        summary = summarise(rows)
        summary.update(inputs=inputs, params=as_params(config), scorer_version=SCORER_VERSION,
                       fingerprint=fingerprint, failures=failures, source=source,
                       source_relative=relative, split=split)  # fmt: skip
        write_outputs(rows, summary, eval_dir, base)
        _write_manifest(eval_dir, base, summary)
    return summary


def _same_source(previous: dict, source: str, relative: str, predictions_hash: str) -> bool:
    """Whether results already under this name were scored from these predictions: the same
    file relative to the results folder (so a moved or copied workspace keeps its results), or
    the same content; entries written before `source_relative` compare the absolute path."""
    if previous.get("inputs", {}).get("predictions") == predictions_hash:
        return True
    if "source_relative" in previous:
        return previous["source_relative"] == relative
    return previous.get("source", source) == source


def scored_metric_cache(eval_dir: Path, base: str) -> str | None:
    """The fingerprint of the metric cache the `base` results in `eval_dir` were scored on
    (None when the folder holds none)."""
    entry = _manifest_entry(eval_dir, base)
    summary = eval_dir / f"{base}_summary.json"
    if entry is None and summary.exists():  # two-stage results keep theirs in their summary
        entry = json.loads(summary.read_text())
    return entry.get("inputs", {}).get("metric_cache") if entry else None


def _manifest_entry(eval_dir: Path, base: str) -> dict | None:
    existing = read_manifest(eval_dir)
    return existing.extra.get("splits", {}).get(base) if existing else None


def _write_manifest(eval_dir: Path, split: str, summary: dict) -> None:
    """eval/manifest.json: one entry per result set (file name base) of the folder (DESIGN.md:
    every artifact folder has one)."""
    existing = read_manifest(eval_dir)
    splits = dict(existing.extra.get("splits", {})) if existing else {}
    splits[split] = {
        k: summary[k] for k in ("fingerprint", "inputs", "epdms", "num_valid", "num_invalid",
                                "source", "source_relative")
    }
    splits[split]["failed"] = len(summary["failures"])
    manifest = Manifest(
        stage="evaluate",
        params=summary["params"],
        builder_version=SCORER_VERSION,
        inputs={f"{s}/{k}": v for s, e in splits.items() for k, v in e["inputs"].items()},
        counts={f"{s}/valid": e["num_valid"] for s, e in splits.items()},
        failures=summary["failures"],
        extra={"splits": splits},
    )
    manifest.write(eval_dir)
