"""Stage-2 follow-up scenes of NAVSIM v2's two-stage protocol, rendered exactly from the world.

    manifest = generate_followups(Workspace.at("data"), FollowupConfig(groups_per_log=2))

navsim's `navhard_two_stage` pairs each stage-1 scene (a now/prev pair 0.5 s apart) with 5-20
synthetic follow-ups that start where a plan could have taken the car 4 s later (and 3.5 s for
the prev frame), from perturbed ego states: a lateral offset or another speed
(navsim docs/metrics.md, reference navsim_v2_metrics.md §3). navsim ships them pre-rendered; we
replay the log's world (same seed, so the same agents and lights) to 2 s after the "now" frame,
fork it once per perturbation, move the ego off the expert's state there, and let the world run
on: the expert drives back from the perturbed state (its continuation is the human trajectory),
traffic reacts to the perturbed ego, cameras and LiDAR go through the world's renderers.

One branch holds both scenes of a pair: frames t_now + 2.0 ... 9.0 s at 2 Hz; `syn_prev` is
frames 0-11 (current frame 3.5 s), `syn_now` frames 1-12 (current frame 4.0 s), so the pair is
0.5 s apart on one trajectory, as navsim's EC pairing needs. The EXTENDED_FRAMES frames after
each scene's window go to its `extended_*` lists (navsim reads those past the end of `frames`,
synth/output/synthetic_pickles.py). Written as navsim lays out a two-stage split (docs/install.md),
in a folder of the data root named after the split (`navhard` -> `navhard_two_stage/`, so a
second split never touches the first one's scenes):

    <split>_two_stage/synthetic_scene_pickles/<17-hex token>.pkl   navsim Scene.save_to_disk
    <split>_two_stage/sensor_blobs/<log>/<CAM>/<token>.jpg, .../MergedPointCloud/<token>.pcd
    <split>_two_stage/openscene_meta_datas/<syn_now>.pkl   the pair's 5 history frames as
        OpenScene frame dicts (syn_prev = [:-1], syn_now = [1:]: navsim dataloader_private.py)
    <split>_two_stage/synthetic_scenes_attributes.csv   one row per synthetic scene
    <split>_two_stage/manifest.json

plus the split itself (`splits/<split>.toml` and `train_test_split/<split>.yaml`) with navsim's
`reactive_all_mapping`.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import io
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from flowdrive_pipeline import atomic
from flowdrive_pipeline.config import as_params
from flowdrive_pipeline.errors import ConfigError, DataError
from flowdrive_pipeline.manifest import Manifest, is_up_to_date, read_manifest
from flowdrive_pipeline.navsim.logs import read_log
from flowdrive_pipeline.navsim.numpy_pickle import portable_dumps
from flowdrive_pipeline.navsim.scenarios import read_scenario_tags
from flowdrive_pipeline.navsim.splits import SplitSpec, load_split, write_workspace_split
from flowdrive_pipeline.parallel import check_failure_rate, run_items
from flowdrive_pipeline.synth.generate import LogJob, write_sensors
from flowdrive_pipeline.synth.map.town import build_network
from flowdrive_pipeline.synth.output.logs import annotations, camera_entries, log_frames
from flowdrive_pipeline.synth.output.synthetic_pickles import scene_pickle
from flowdrive_pipeline.synth.sensors.rigs import rendered_camera_rigs
from flowdrive_pipeline.synth.stage import SynthConfig, log_jobs
from flowdrive_pipeline.synth.traffic.fleet import DT, lateral_offsets
from flowdrive_pipeline.synth.traffic.spawn import WorldParams
from flowdrive_pipeline.synth.traffic.world import (
    STEPS_PER_FRAME,
    WorldState,
    advance_world,
    fork_world,
    record_world,
    start_world,
)
from flowdrive_pipeline.workspace import Workspace, two_stage_folder

STAGE = "synth-followups"
# 2: extended_* as nuPlan objects, the frames after the window; 3: a folder per split,
#    openscene_meta_datas/ and synthetic_scenes_attributes.csv
BUILDER_VERSION = "3"
ATTRIBUTE_COLUMNS = ("token", "log_name", "pair_token", "role", "stage_one_token",
                     "corresponding_original_scene", "lateral_offset_m", "speed_factor")
FORK_OFFSET_S = 2.0  # branch start after "now": the first history frame of syn_prev (3.5 s)
NUM_HISTORY, NUM_FUTURE = 4, 8  # navhard_two_stage scene filter
EXTENDED_FRAMES = 2  # frames after a scene's window, in its extended_* lists (1 s)
# t_now + 2.0 .. 9.0 s: syn_prev's window starts at frame 0, syn_now's at 1
BRANCH_FRAMES = 1 + NUM_HISTORY + NUM_FUTURE + EXTENDED_FRAMES
SENSOR_FRAMES = 5  # branch frames with sensors: the history frames of both scenes (2.0-4.0 s)
RECOVERY_MIN_M, RECOVERY_TIME_S = 40.0, 6.0  # the expert steers back over max(40 m, 6 s)
PLAIN_TAGS = frozenset({"cruise", "stop"})  # scenario tags of scenes where nothing happens


@dataclass
class FollowupConfig:
    split: str = "navhard"  # the split written; its scenes go to <data root>/<split>_two_stage/
    source_split: str = "navtest"  # stage-1 scenes are drawn from this split
    groups_per_log: int = 2  # stage-1 now/prev groups per log (evenly spaced over the log)
    lateral_offsets: str = "-1.0,-0.5,0.0,0.5,1.0"  # m, left positive
    speed_factors: str = "0.8,1.0,1.2"  # x the expert's speed at the branch start
    workers: int = 0  # worker processes (0: all cores)
    max_failure_rate: float = 0.0  # share of logs that may fail

    @property
    def perturbations(self) -> tuple[tuple[float, float], ...]:
        """(lateral offset, speed factor) of every follow-up of a group."""
        lateral = [float(v) for v in self.lateral_offsets.split(",") if v.strip()]
        speed = [float(v) for v in self.speed_factors.split(",") if v.strip()]
        return tuple((d, s) for d in lateral for s in speed)

    def validate(self) -> None:
        try:
            count = len(self.perturbations)
        except ValueError as exc:
            raise ConfigError(f"synth-followups: offsets/factors must be numbers ({exc})") from None
        if not 5 <= count <= 20:  # navhard: 5-20 follow-ups per group
            raise ConfigError(f"synth-followups: {count} follow-ups per group, need 5-20")
        if any(s < 0 for _, s in self.perturbations) or self.groups_per_log < 1:
            raise ConfigError("synth-followups: speed factors >= 0 and groups_per_log >= 1")
        if self.workers < 0 or not 0.0 <= self.max_failure_rate <= 1.0:
            raise ConfigError("synth-followups: workers >= 0, 0 <= max_failure_rate <= 1")


@dataclass(frozen=True)
class Group:
    now_index: int  # frame index of the stage-1 "now" frame in its log
    now_token: str
    prev_token: str
    now_timestamp: int  # µs
    log_tokens: tuple[str, ...]  # every frame token of the log (corresponding original scenes)


@dataclass(frozen=True)
class FollowupJob:
    log: LogJob
    groups: tuple[Group, ...]
    perturbations: tuple[tuple[float, float], ...]
    folder: str = "navhard_two_stage"  # two_stage_folder(split): the split's own folder


def synthetic_token(*parts: object) -> str:
    """17-hex token: navsim tells synthetic scenes by this length (metric_cache_processor.py)."""
    return hashlib.sha256("/".join(map(str, parts)).encode()).hexdigest()[:17]


def perturb_ego(world: WorldState, lateral: float, speed_factor: float) -> None:
    """Move the expert ego `lateral` m sideways and scale its speed; it then steers back to its
    lane like the end of a lane change (expert.py's quintic profile) over a long distance."""
    fleet = world.fleet  # the ego's lateral manoeuvre state is fleet row 0 (traffic/fleet.py)
    offset = float(lateral_offsets(fleet)[0][0])
    fleet.v[0] = float(fleet.v[0]) * speed_factor
    if lateral == 0.0:
        return
    fleet.lat0[0] = offset + lateral
    fleet.lat_travel[0] = 0.0
    fleet.lat_length[0] = max(RECOVERY_MIN_M, RECOVERY_TIME_S * float(fleet.v[0]))


def _retoken(
    frames: list[dict[str, Any]],
    record: Any,
    job: LogJob,
    group: Group,
    perturbation: tuple[float, float],
) -> None:
    """Give the branch frames 17-hex tokens (naming the perturbation, so other offsets never
    reuse a cache), times after the group's now frame, and sensor paths (history frames only)
    under the synthetic sensor folder."""
    log = job.ident.log_name
    rigs = rendered_camera_rigs(job.width, job.height, tuple(job.cameras))
    lateral, speed = perturbation
    tokens = [synthetic_token(log, group.now_token, lateral, speed, j) for j in range(len(frames))]
    for j, frame in enumerate(frames):
        frame["token"] = tokens[j]
        frame["timestamp"] = group.now_timestamp + int(round((FORK_OFFSET_S + 0.5 * j) * 1e6))
        frame["sample_prev"] = tokens[j - 1] if j else None
        frame["sample_next"] = tokens[j + 1] if j + 1 < len(tokens) else None
        frame["cams"] = camera_entries(log, tokens[j], rigs)
        # history frames always get a cloud (empty without LiDAR: DESIGN.md navsim interop)
        sensors = j < SENSOR_FRAMES
        frame["lidar_path"] = f"{log}/MergedPointCloud/{tokens[j]}.pcd" if sensors else None
        pose = record.ego_pose[j * STEPS_PER_FRAME]
        frame["anns"] = annotations(record.snapshots[j], pose, tokens[j], log)


def _original_token(group: Group, seconds_after_now: float) -> str | None:
    index = group.now_index + int(round(seconds_after_now / 0.5))
    return group.log_tokens[index] if index < len(group.log_tokens) else None


def write_branch(
    job: FollowupJob, group: Group, world: WorldState, fork_step: int, branch: int
) -> list[dict[str, Any]]:
    """Simulate (from `fork_step` on), render and write one perturbed branch; returns the
    attribute rows of its (syn_now, syn_prev) scenes, syn_now first."""
    workspace = Workspace.at(job.log.root)
    network = build_network(job.log.ident.map_location)
    record = record_world(world, network, fork_step, BRANCH_FRAMES, WorldParams().tail_s)
    rigs = rendered_camera_rigs(job.log.width, job.log.height, tuple(job.log.cameras))
    frames = log_frames(record, network, job.log.ident, rigs)
    _retoken(frames, record, job.log, group, job.perturbations[branch])
    sensor_job = dataclasses.replace(job.log, data_split=job.folder)
    head = dataclasses.replace(record, snapshots=record.snapshots[:SENSOR_FRAMES])
    write_sensors(sensor_job, head, frames[:SENSOR_FRAMES])
    out = workspace.synthetic_scenes_dir(job.folder)
    scenes, rows = {}, []
    for name, first, stage_one, after in (
        ("prev", 0, group.prev_token, 3.5),
        ("now", 1, group.now_token, 4.0),
    ):
        window = frames[first : first + NUM_HISTORY + NUM_FUTURE + EXTENDED_FRAMES]
        token = window[NUM_HISTORY - 1]["token"]
        original = _original_token(group, after)
        payload = scene_pickle(
            window, NUM_HISTORY, NUM_FUTURE, job.log.cameras, original, stage_one
        )
        atomic.write_bytes(out / f"{token}.pkl", payload)
        scenes[name] = token
        rows.append({"token": token, "log_name": job.log.ident.log_name, "role": name,
                     "stage_one_token": stage_one, "corresponding_original_scene": original,
                     "lateral_offset_m": job.perturbations[branch][0],
                     "speed_factor": job.perturbations[branch][1]})  # fmt: skip
    meta = workspace.synthetic_meta_dir(job.folder) / f"{scenes['now']}.pkl"
    atomic.write_bytes(meta, portable_dumps(frames[:SENSOR_FRAMES]))
    for row, pair in zip(rows[::-1], (scenes["prev"], scenes["now"]), strict=True):
        row["pair_token"] = pair  # syn_now's partner is syn_prev and back
    return rows[::-1]


def generate_log_followups(job: FollowupJob) -> dict[str, Any]:
    """All groups of one log: one replay of its world, one fork per perturbation."""
    started = time.perf_counter()
    network = build_network(job.log.ident.map_location)
    rng = np.random.default_rng([job.log.ident.seed, job.log.ident.index])  # generate.simulate_job
    world = start_world(network, rng, rates=job.log.scenarios)
    step = 0
    warm = int(round(WorldParams().warmup_s / DT))
    mapping, attributes = [], []
    for group in job.groups:
        fork_step = warm + group.now_index * STEPS_PER_FRAME + int(round(FORK_OFFSET_S / DT))
        advance_world(world, network, step, fork_step)
        step = fork_step
        pairs = []
        for branch, (lateral, speed) in enumerate(job.perturbations):
            fork = fork_world(world, network)
            perturb_ego(fork, lateral, speed)
            rows = write_branch(job, group, fork, fork_step, branch)
            pairs.append([row["token"] for row in rows])  # [syn_now, syn_prev]
            attributes += rows
        mapping.append([group.now_token, group.prev_token, pairs])
    return {
        "log": job.log.ident.log_name,
        "mapping": mapping,
        "attributes": attributes,
        "seconds": time.perf_counter() - started,
    }


def world_config(workspace: Workspace) -> SynthConfig:
    """The SynthConfig the world in `raw/` was made with (its manifest's parameters)."""
    manifest = read_manifest(workspace.raw)
    if manifest is None or manifest.stage != "synth":
        raise DataError(workspace.raw, "no world written by `flowdrive synth` here: run it first")
    known = {f.name for f in dataclasses.fields(SynthConfig)}
    return SynthConfig(**{k: v for k, v in manifest.params.items() if k in known})


def _spread(candidates: list[int], count: int) -> list[int]:
    """Up to `count` of `candidates`, evenly spaced (first and last included)."""
    if not candidates or count <= 0:
        return []
    picks = np.linspace(0, len(candidates) - 1, min(count, len(candidates)))
    return sorted({candidates[int(round(p))] for p in picks})


def select_groups(
    tokens: tuple[str, ...],
    log_tokens: tuple[str, ...],
    count: int,
    interesting: frozenset[str] = frozenset(),
) -> list[int]:
    """Frame indices of up to `count` stage-1 "now" frames: the frame and its predecessor
    (0.5 s earlier) must both be scenes of the source split, and the log must hold the 8
    future frames of navhard's scene filter. navhard is filtered towards interesting scenes
    (navsim docs/splits.md): frames tagged with a scenario (`interesting`) come first, spread
    over the log, then untagged ones fill the rest."""
    listed = set(tokens)
    candidates = [
        f
        for f in range(1, len(log_tokens) - NUM_FUTURE)
        if log_tokens[f] in listed and log_tokens[f - 1] in listed
    ]
    tagged = _spread([f for f in candidates if log_tokens[f] in interesting], count)
    rest = [f for f in candidates if f not in tagged]
    return sorted(tagged + _spread(rest, count - len(tagged)))


def followup_jobs(workspace: Workspace, config: FollowupConfig) -> list[FollowupJob]:
    """One job per log of the source split that has at least one group."""
    source = load_split(config.source_split, workspace)
    world = world_config(workspace)
    # scenes with a scenario beyond plain driving (navsim/scenarios.py; none on real data)
    interesting = frozenset(
        t for t, tags in read_scenario_tags(workspace).items() if set(tags) - PLAIN_TAGS
    )
    jobs = []
    for log_job in log_jobs(workspace, world):
        if log_job.data_split != source.data_split:
            continue
        if source.logs is not None and log_job.ident.log_name not in source.logs:
            continue
        path = workspace.logs_dir(log_job.data_split) / f"{log_job.ident.log_name}.pkl"
        frames = read_log(path)
        log_tokens = tuple(f.token for f in frames)
        groups = tuple(
            Group(f, log_tokens[f], log_tokens[f - 1], frames[f].timestamp, log_tokens)
            for f in select_groups(
                source.tokens or log_tokens, log_tokens, config.groups_per_log, interesting
            )
        )
        if groups:
            folder = two_stage_folder(config.split)
            jobs.append(FollowupJob(log_job, groups, config.perturbations, folder))
    return jobs


def expected_manifest(workspace: Workspace, config: FollowupConfig) -> Manifest:
    params = as_params(config)
    for key in ("workers", "max_failure_rate"):  # do not change the scenes
        params.pop(key)
    world = read_manifest(workspace.raw)
    inputs = {"world": world.fingerprint if world is not None else "missing"}
    return Manifest(STAGE, params, inputs=inputs, builder_version=BUILDER_VERSION)


def write_two_stage_split(
    workspace: Workspace, config: FollowupConfig, mapping: list[list[Any]]
) -> SplitSpec:
    """The split (splits/<split>.toml + train_test_split/<split>.yaml): the stage-1 now/prev
    tokens and navsim's mapping."""
    source = load_split(config.source_split, workspace)
    groups = tuple((now, prev, tuple(tuple(p) for p in pairs)) for now, prev, pairs in mapping)
    stage_one = tuple(t for now, prev, _ in groups for t in (now, prev))
    spec = SplitSpec(
        config.split,
        source.data_split,
        tokens=stage_one,
        num_history_frames=NUM_HISTORY,
        num_future_frames=NUM_FUTURE,
        description=(
            f"two-stage {config.split}-like split: {len(groups)} groups, {len(stage_one)} "
            f"stage-1 and {2 * sum(len(p) for _, _, p in groups)} stage-2 scenes"
        ),
        synthetic_scenes=two_stage_folder(config.split),
        reactive_all_mapping=groups,
        include_synthetic_scenes=True,
    )
    write_workspace_split(workspace, spec)
    return spec


def write_attributes(workspace: Workspace, folder: str, rows: list[dict[str, Any]]) -> None:
    """`synthetic_scenes_attributes.csv`: per synthetic scene its log, pair, the stage-1 scene
    it follows and its perturbation (columns ATTRIBUTE_COLUMNS, sorted by token)."""
    out = io.StringIO()
    writer = csv.DictWriter(out, ATTRIBUTE_COLUMNS, lineterminator="\n")
    writer.writeheader()
    writer.writerows(sorted(rows, key=lambda r: r["token"]))
    atomic.write_text(workspace.synthetic_attributes(folder), out.getvalue())


def check_folder_free(workspace: Workspace, config: FollowupConfig) -> None:
    """A two-stage folder holds one split's scenes: refuse to write another split into it."""
    folder = two_stage_folder(config.split)
    owner = read_manifest(workspace.raw / folder)
    if owner is not None and owner.params.get("split") != config.split:
        raise DataError(workspace.raw / folder,
                        f"holds the synthetic scenes of split {owner.params.get('split')!r}; "
                        f"not overwriting them with split {config.split!r} (choose another "
                        "--split)")  # fmt: skip


def generate_followups(workspace: Workspace, config: FollowupConfig) -> Manifest:
    """Every log's follow-ups and the split; skipped when made with the same parameters from
    the same world."""
    folder = workspace.raw / two_stage_folder(config.split)
    expected = expected_manifest(workspace, config)
    if is_up_to_date(folder, expected):
        return read_manifest(folder) or expected
    check_folder_free(workspace, config)
    jobs = followup_jobs(workspace, config)
    if not jobs:
        raise DataError(workspace.raw, f"no stage-1 groups in split {config.source_split!r}")
    mapping, attributes, failures, seconds = [], [], {}, 0.0
    desc = "synth follow-ups"
    for outcome in run_items(generate_log_followups, jobs, workers=config.workers or None,
                             desc=desc):  # fmt: skip
        if outcome.ok:
            mapping.extend(outcome.value["mapping"])
            attributes.extend(outcome.value["attributes"])
            seconds += outcome.value["seconds"]
        else:
            failures[outcome.item.log.ident.log_name] = outcome.error
    check_failure_rate(STAGE, failures, len(jobs), config.max_failure_rate)
    mapping.sort(key=lambda g: g[0])
    spec = write_two_stage_split(workspace, config, mapping)
    write_attributes(workspace, folder.name, attributes)
    stage_two = len(spec.synthetic_tokens)
    expected.counts = {"groups": len(mapping), "stage_one": 2 * len(mapping),
                       "stage_two": stage_two}  # fmt: skip
    expected.failures = failures
    expected.extra = {"seconds_per_stage_two_scene": seconds / max(stage_two, 1)}
    expected.write(folder)
    return expected
