"""The workspace layout (DESIGN.md "Workspace"): one place that knows every artifact path."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

# navsim's folders of synthetic follow-up scenes end so (`navhard_two_stage`, `warmup_two_stage`).
TWO_STAGE_SUFFIX = "_two_stage"


@dataclass(frozen=True)
class Workspace:
    """Paths of every artifact under one workspace root (default `data/`)."""

    root: Path

    @classmethod
    def at(cls, root: str | Path = "data") -> Workspace:
        return cls(Path(root))

    # raw NAVSIM / OpenScene layout
    @property
    def raw(self) -> Path:
        return self.root / "raw"

    def logs_dir(self, data_split: str) -> Path:
        """`navsim_logs/<split>/` holding one `<log>.pkl` per log."""
        return self.raw / "navsim_logs" / data_split

    def sensor_blobs_dir(self, data_split: str) -> Path:
        """`sensor_blobs/<split>/`: camera `data_path` and `lidar_path` are relative to it.

        Synthetic (two-stage) scenes keep theirs beside their pickles, as navsim's
        `synthetic_sensor_path`: `<name>_two_stage/sensor_blobs/`.
        """
        if data_split.endswith(TWO_STAGE_SUFFIX):
            return self.raw / data_split / "sensor_blobs"
        return self.raw / "sensor_blobs" / data_split

    def synthetic_scenes_dir(self, name: str) -> Path:
        """navsim's `synthetic_scenes_path`: `<name>_two_stage/synthetic_scene_pickles/`."""
        return self.raw / name / "synthetic_scene_pickles"

    @property
    def raw_maps(self) -> Path:
        """nuPlan map root: `nuplan-maps-v1.0.json` and `<location>/<version>/map.gpkg`."""
        return self.raw / "maps"

    # derived artifacts
    def cache_dir(self, split: str) -> Path:
        return self.root / "cache" / split

    def metric_cache_dir(self, split: str) -> Path:
        return self.cache_dir(split) / "metric"

    @property
    def maps(self) -> Path:
        return self.root / "maps"

    def map_parquet(self, map_name: str) -> Path:
        return self.maps / f"{map_name}.parquet"

    def anchors_dir(self, k: int) -> Path:
        return self.root / "anchors" / f"k{k}"

    def fields_dir(self, param_id: str) -> Path:
        return self.root / "fields" / param_id

    def run_dir(self, run: str) -> Path:
        return self.root / "runs" / run

    def report_dir(self, name: str) -> Path:
        return self.root / "reports" / name


# Split manifests live in the repository, not in the workspace.
REPO_ROOT = Path(__file__).resolve().parent.parent
SPLITS_DIR = REPO_ROOT / "manifests" / "splits"
EXPERIMENTS_DIR = REPO_ROOT / "manifests" / "experiments"
STAGES_DIR = REPO_ROOT / "stages"
