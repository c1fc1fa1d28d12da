"""Perception metrics of a predicted split: per-scene counts (model/perception_metrics.py) of the
perception the plans were made from, and a small sample of predicted vs ground-truth BEV.

    perception = PerceptionRecorder(model)  # hooks model.perception
    for batch in loader:
        out = model.predict(batch, noise)
        perception.update(batch, out)
    perception.close()
    perception.write(table_path, sample_path)

The perception outputs come from the same forward pass as the plans: a forward hook on the
model's `perception` module catches them, so nothing is computed twice. Models without one (the
ego-status MLP) or whose perception outputs nothing to score (ground-truth perception without a
flow head) write no table. Flow-field targets are not part of the prediction inputs, so
`with_field_targets` adds the split's fields of the run's own parameters when they exist.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import torch
from torch.utils.data import Dataset

from flowdrive_pipeline import atomic
from flowdrive_pipeline.errors import DataError
from flowdrive_pipeline.model.perception_metrics import (
    PerceptionTally,
    scene_counts,
    semantic_classes,
)
from flowdrive_pipeline.storage.rows import RowReader
from flowdrive_pipeline.workspace import RunFolder, Workspace

SAMPLE_SCENES = 4  # scenes of predicted vs ground-truth BEV kept for the report's figure


class PerceptionRecorder:
    """Catches the perception outputs of `model.predict` and tallies their per-scene counts."""

    def __init__(self, model: torch.nn.Module, sample: int = SAMPLE_SCENES) -> None:
        self.module = getattr(model, "perception", None)
        self.tally = PerceptionTally()
        self.sample_size = sample
        self.sample: list[dict[str, Any]] = []
        self._caught: dict[str, Any] = {}
        self._hook: Any = None
        if self.module is not None:
            self._hook = self.module.register_forward_hook(self._catch)

    def close(self) -> None:
        """Remove the hook (the tally and sample stay)."""
        if self._hook is not None:
            self._hook.remove()
            self._hook = None

    def _catch(self, module: torch.nn.Module, inputs: Any, output: dict[str, Any]) -> None:
        self._caught = output

    def update(self, batch: dict[str, Any], prediction: dict[str, Any]) -> None:
        """Count the scenes of `batch` from the perception of the `predict` call just made."""
        out, self._caught = self._caught, {}
        fields = prediction.get("fields")  # destandardised by predict()
        self.tally.add(list(batch["token"]), scene_counts(out, batch, fields))
        if "bev_semantic_logits" in out:
            self._keep_sample(batch, out)

    def _keep_sample(self, batch: dict[str, Any], out: dict[str, Any]) -> None:
        semantic = semantic_classes(out["bev_semantic_logits"])  # (B, 128, 256)
        for i in range(min(len(batch["token"]), self.sample_size - len(self.sample))):
            self.sample.append({
                "token": batch["token"][i],
                "pred_semantic": semantic[i].to(torch.uint8).cpu().numpy(),
                "gt_semantic": batch["bev_semantic"][i].to(torch.uint8).cpu().numpy(),
                "pred_boxes": out["agent_boxes"][i, :, :5].float().cpu().numpy(),  # (A, 5)
                "pred_exists": (out["agent_logits"][i].float().sigmoid() >= 0.5).cpu().numpy(),
                "gt_boxes": batch["agent_states"][i, :, :5].float().cpu().numpy(),  # (30, 5)
                "gt_labels": batch["agent_labels"][i].bool().cpu().numpy(),
            })  # fmt: skip

    def write(self, table_path: Path, sample_path: Path) -> dict[str, Path]:
        """The per-scene parquet (token + count columns) and the BEV sample (npz), atomically;
        nothing when the model had no perception outputs to score."""
        if not len(self.tally):
            return {}
        columns = {"token": pa.array(self.tally.tokens, pa.string())}
        columns.update({k: pa.array(v) for k, v in sorted(self.tally.table().items())})
        atomic.write_parquet(table_path, pa.table(columns))
        written = {"perception": table_path}
        if self.sample:
            arrays = {k: np.stack([s[k] for s in self.sample]) for k in self.sample[0]}
            with atomic.atomic_path(sample_path) as tmp, open(tmp, "wb") as f:
                np.savez_compressed(f, **arrays)
            written["perception_sample"] = sample_path
        return written


def perception_paths(run_dir: Path, split: str, out: str = "") -> tuple[Path, Path]:
    """Where the perception table and sample go: runs/<run>/perception/<split>.parquet and
    <split>_sample.npz, or beside `--out` as <stem>_perception.parquet / _perception.npz."""
    if out:
        stem = Path(out).stem
        return (Path(out).with_name(f"{stem}_perception.parquet"),
                Path(out).with_name(f"{stem}_perception.npz"))  # fmt: skip
    folder = RunFolder(run_dir)
    return folder.perception_table(split), folder.perception_sample(split)


class FieldTargets(Dataset):
    """A CacheDataset with the flow-field targets `u_risk`, `u_lane` of a fields artifact added
    to every sample (NaN where the fields of that scene are not valid, so no row is dropped)."""

    def __init__(self, base: Any, fields_folder: Path, valid_rows: np.ndarray) -> None:
        self.base = base
        self.tokens_all, self.rows = base.tokens_all, base.rows  # predict's token lookup
        self.paths = {name: fields_folder / name for name in ("u_risk", "u_lane")}
        self.valid = set(int(r) for r in valid_rows)
        self._reader: RowReader | None = None

    def __len__(self) -> int:
        return len(self.base)

    def __getitem__(self, index: int) -> dict[str, Any]:
        sample = self.base[index]
        if self._reader is None:
            self._reader = RowReader(self.paths)
        row = int(self.rows[index])
        values = self._reader.read(row)
        for name, value in values.items():
            field = torch.from_numpy(value.astype(np.float32))
            sample[name] = field if row in self.valid else torch.full_like(field, float("nan"))
        return sample

    def __getstate__(self) -> dict[str, Any]:
        return {**self.__dict__, "_reader": None}


def run_fields(run_dir: Path) -> str | None:
    """The fields param-id the run was trained on (its config.toml), or None."""
    path = RunFolder(run_dir).config_toml
    if not path.exists():
        return None
    fields = tomllib.loads(path.read_text()).get("train", {}).get("fields")
    return fields if fields and fields != "auto" else None


def with_field_targets(dataset: Any, ws: Workspace, split: str, run_dir: Path) -> Any:
    """`dataset` with the split's flow-field targets of the run's field parameters, when the
    run has a flow head's fields and the split has fields of those parameters; else unchanged
    (the report then shows no field error for the run)."""
    from flowdrive_pipeline.cache.dataset import FIELDS_STORE, CacheDataset
    from flowdrive_pipeline.train.data import matching_fields

    param_id = run_fields(run_dir)
    if param_id is None:
        return dataset
    try:
        matched = matching_fields(ws, split, param_id)
        checked = CacheDataset(ws, split, fields=matched)  # refuses stale fields
    except DataError as exc:
        print(f"no field error for this run: {exc}")
        return dataset
    return FieldTargets(dataset, ws.fields_dir(matched) / FIELDS_STORE, checked.rows)
