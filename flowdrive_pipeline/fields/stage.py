"""`flowdrive fields`: U_risk / U_lane targets (FlowDrive eq. 2, 3) for every cached scene.

    result = run_fields(FieldsConfig(sigma=20.0), Workspace.at("data"))

One folder per parameter set, `data/fields/<param-id>/` (fields.zarr + valid.npy +
manifest.json), row-aligned with `data/cache/<split>/scenes.parquet`; a changed parameter gives
a new param-id and leaves the other folders intact. Raw scenes and maps come from the data
layer (no sensors). Resumable like `cache`; failed scenes are retried on every run,
`force=True` starts afresh, and one run at a time writes a folder (`.lock`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from flowdrive_pipeline import atomic
from flowdrive_pipeline.cache.store import require_cache
from flowdrive_pipeline.config import as_params, check_numbers
from flowdrive_pipeline.errors import ConfigError, DataError
from flowdrive_pipeline.fields.potentials import FieldGrid
from flowdrive_pipeline.fields.scene_fields import (
    FIELDS_VERSION,
    SIGMA_UNITS,
    FieldParams,
    scene_fields,
)
from flowdrive_pipeline.locking import store_lock
from flowdrive_pipeline.manifest import MANIFEST_NAME, Manifest, read_manifest, stable_hash
from flowdrive_pipeline.navsim.maps import load_map_cached
from flowdrive_pipeline.navsim.scene import Scene
from flowdrive_pipeline.navsim.scene_refs import (
    SceneCut,
    SceneRef,
    held_batcher,
    index_split,
    row_batcher,
    scene_batches,
)
from flowdrive_pipeline.navsim.splits import load_split
from flowdrive_pipeline.runner import RUNNER_PARAMS, RunnerConfig
from flowdrive_pipeline.storage.rows import (
    PROGRESS,
    RowStore,
    Schema,
    arrays_only,
    fill_rows,
    resume_or_reset,
)
from flowdrive_pipeline.workspace import Workspace

FIELDS_STORE = "fields.zarr"
RUNTIME_PARAMS = (*RUNNER_PARAMS, "flush_every")


@dataclass
class FieldsConfig(RunnerConfig):
    """Defaults: stages/fields.toml [params] (runner fields: runner.RunnerConfig)."""

    split: str = "navtrain"  # cached split whose rows the fields align with
    sigma: float = 10.0  # eq. 2 spread, in sigma_unit (10 BEV pixels = 2.5 m)
    eta: float = 1.0  # eq. 2 risk weight
    k_lat: float = 1.0  # eq. 3 lateral weight
    k_lon: float = 10.0  # eq. 3 longitudinal weight
    sigma_unit: str = "bev_px"  # "bev_px" (0.25 m LiDAR BEV pixels), "m" or "cells" (of the grid)
    x_min: float = -8.0  # grid extent in the ego frame, metres (axis 0 = x forward); reaches
    x_max: float = 56.0  # the anchors' 4 s end points (up to ~55 m), not only +-32 m
    y_min: float = -32.0  # axis 1 = y left
    y_max: float = 32.0
    resolution: float = 0.5  # metres per cell
    risk_scale: float = 1.0  # u_risk = min(U_risk / risk_scale, 1): one agent peaks at eta = 1
    lane_scale: float = 1000.0  # u_lane = min((U_lane - grid min) / lane_scale, 1)
    shard_size: int = 1024
    flush_every: int = 256

    def validate(self) -> None:
        self.validate_runner("fields")
        check_numbers(self, "fields",
                      positive=("sigma", "resolution", "risk_scale", "lane_scale", "shard_size",
                                "flush_every"),
                      non_negative=("eta", "k_lat", "k_lon"))
        if self.x_max <= self.x_min or self.y_max <= self.y_min:
            raise ConfigError("fields: grid extent must have x_max > x_min and y_max > y_min")
        if self.sigma_unit not in SIGMA_UNITS:
            raise ConfigError(f"fields: sigma_unit must be one of {', '.join(SIGMA_UNITS)}")

    def field_params(self) -> FieldParams:
        grid = FieldGrid(self.x_min, self.x_max, self.y_min, self.y_max, self.resolution)
        return FieldParams(self.sigma, self.eta, self.k_lat, self.k_lon, self.sigma_unit, grid,
                           self.risk_scale, self.lane_scale)

    def work_params(self) -> dict[str, object]:
        """The parameters that determine the stored fields (the manifest's `params`)."""
        return {k: v for k, v in as_params(self).items() if k not in RUNTIME_PARAMS}


def fields_param_id(config: FieldsConfig) -> str:
    """Folder name of a parameter set: readable main parameters + a hash of all of them."""
    return (f"{config.split}-s{config.sigma:g}-e{config.eta:g}-kl{config.k_lat:g}"
            f"-kn{config.k_lon:g}-{stable_hash(config.work_params(), 8)}")


def fields_schema(config: FieldsConfig) -> Schema:
    hf, wf = config.field_params().grid.shape
    grid, vec = ((hf, wf), "float32"), ((2, hf, wf), "float32")
    return {FIELDS_STORE: {"u_risk": grid, "u_lane": grid, "flow_risk": vec, "flow_lane": vec,
                           "u_risk_raw": grid, "u_lane_raw": grid}}


@dataclass(frozen=True)
class FieldBuilder:
    """`scene -> arrays`, run in worker processes (maps loaded once per process)."""

    workspace: Workspace
    params: FieldParams

    def __call__(self, scene: Scene) -> dict:
        return scene_fields(scene, load_map_cached(self.workspace, scene.map_name), self.params)


@dataclass
class FieldsResult:
    param_id: str
    manifest: Manifest
    skipped: bool
    computed: int = 0


def cached_refs(workspace: Workspace, split: str, failures: dict[str, str] | None = None,
                run_kwargs: dict[str, Any] | None = None) -> dict[int, SceneRef]:
    """cache row -> ref of its raw scene (read log by log, `index_split`). With `failures`,
    the cached tokens of a log that is now unreadable are recorded there and left out."""
    from flowdrive_pipeline.cache.store import CacheStore

    tokens = CacheStore(workspace.cache_dir(split)).tokens()
    load_failures: dict[str, str] = {}
    refs = index_split(workspace, split, failures=None if failures is None else load_failures,
                       run_kwargs=run_kwargs)
    by_token = {ref.token: ref for ref in refs}
    missing = [t for t in tokens if t not in by_token]
    if missing and load_failures and failures is not None:
        reason = "log unreadable: " + "; ".join(sorted(set(load_failures.values())))[:300]
        failures.update({t: load_failures.get(t, reason) for t in missing})
    elif missing:
        raise DataError(workspace.cache_dir(split),
                        f"{len(missing)} cached tokens are no longer in split {split} "
                        f"(first {missing[0]}): rerun `flowdrive cache`")
    return {row: by_token[t] for row, t in enumerate(tokens) if t in by_token}


def cached_scenes(workspace: Workspace, split: str, failures: dict[str, str] | None = None,
                  only: set[str] | None = None) -> list[Scene]:
    """The raw scenes of the cached split (those of `only`, when given), in cache row order:
    all at once, for looking at a few; the stage reads them log by log. `failures` as
    `cached_refs`."""
    refs = cached_refs(workspace, split, failures)
    rows = [row for row in sorted(refs) if only is None or refs[row].token in only]
    cut = SceneCut.of(load_split(split, workspace))
    scenes = []
    for batch in scene_batches([refs[r] for r in rows], cut, rows):
        for ref, scene, error in batch.load():
            if scene is None:
                raise DataError(ref.source, error or "scene not loaded")
            scenes.append(scene)
    return scenes


def run_fields(config: FieldsConfig, workspace: Workspace, *, scenes: list[Scene] | None = None,
               progress: bool = True, force: bool = False) -> FieldsResult:
    """Compute (or resume, or skip) one parameter set; skipped only when complete and without
    failures, `force` recomputes every scene."""
    cache_fp = require_cache(workspace, config.split)
    param_id = fields_param_id(config)
    folder = workspace.fields_dir(param_id)
    expected = Manifest(stage="fields", params=config.work_params(), inputs={"cache": cache_fp},
                        builder_version=FIELDS_VERSION)
    existing = read_manifest(folder)
    if (not force and existing is not None and not existing.failures
            and existing.fingerprint == expected.fingerprint):
        return FieldsResult(param_id, expected, skipped=True)
    with store_lock(folder, f"fields {param_id}"):
        return _compute(config, workspace, param_id, expected, scenes, progress, force)


def _compute(config: FieldsConfig, workspace: Workspace, param_id: str, expected: Manifest,
             scenes: list[Scene] | None, progress: bool, force: bool) -> FieldsResult:
    folder = workspace.fields_dir(param_id)
    failures: dict[str, str] = {}  # token -> reason; first the scenes of unreadable logs
    run_kwargs = config.run_kwargs(f"fields {param_id}", progress)
    if scenes is None:
        from flowdrive_pipeline.cache.store import CacheStore

        tokens = CacheStore(workspace.cache_dir(config.split)).tokens()
        found = cached_refs(workspace, config.split, failures, run_kwargs)
        # rows of unreadable logs stay not valid (and failed): they are retried next run
        batches = row_batcher(found, load_split(config.split, workspace))
    else:
        tokens = [s.token for s in scenes]
        batches = held_batcher(scenes)
    store = RowStore(folder, fields_schema(config))
    if force:
        (folder / PROGRESS).unlink(missing_ok=True)  # resume_or_reset then starts afresh
    resume_or_reset(folder, expected.fingerprint, (FIELDS_STORE, MANIFEST_NAME),
                    lambda: store.create(len(tokens), config.shard_size))
    row_failures, written = fill_rows(store, FieldBuilder(workspace, config.field_params()),
                                      batches, parts=arrays_only,
                                      flush_every=config.flush_every, run_kwargs=run_kwargs)
    failures.update({tokens[row]: reason for row, reason in sorted(row_failures.items())})
    atomic.write_json(folder / PROGRESS,
                      {"fingerprint": expected.fingerprint, "failures": failures})
    config.check_failures("fields", failures, len(tokens))
    valid = store.valid()
    expected.counts = {"scenes": len(tokens), "valid": int(valid.sum()), "failed": len(failures)}
    expected.failures = failures
    expected.extra = _describe(config)
    expected.write(folder)
    return FieldsResult(param_id, expected, skipped=False, computed=written)


def _describe(config: FieldsConfig) -> dict[str, object]:
    hf, wf = config.field_params().grid.shape
    return {
        "grid": {"shape": [hf, wf], "axis0": "x forward (m)", "axis1": "y left (m)",
                 "cell_centre": "x_min + (i + 0.5) * resolution, y_min + (j + 0.5) * resolution",
                 "frame": "ego (rear axle) of the current frame"},
        "sigma_unit": config.sigma_unit,
        "sigma_m": config.field_params().sigma_m,
        "risk_choice": "sigma 10 in 0.25 m BEV pixels (2.5 m), risk_scale 1, grid x -8..56 m at "
                       "0.5 m: chosen by benchmarks/risk_target_saturation.py (0.5 % of cells "
                       "saturated vs 4.9 % for 10 m / scale 2; target variance within 5 m of "
                       "an agent x3.8; every anchor end point inside the grid vs 65 %)",
        "risk_agents": "all annotated objects of the current frame except the ego "
                       "(vehicle, pedestrian, bicycle, static objects), box centres",
        "lane_centerlines": "baseline paths of the route lanes and connectors; L - s measured "
                            "to the end of the route chain",
        "normalisation": {
            "u_risk": "min(U_risk / risk_scale, 1)",
            "u_lane": "min((U_lane - min over grid of U_lane) / lane_scale, 1)",
            "u_risk_raw, u_lane_raw": "eq. 2 and eq. 3 unnormalised",
            "flow_risk, flow_lane": "(-dU/dx, -dU/dy) of u_risk, u_lane per metre, np.gradient",
        },
        "runtime": {k: v for k, v in as_params(config).items() if k in RUNTIME_PARAMS},
    }
