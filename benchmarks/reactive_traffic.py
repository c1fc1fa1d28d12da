"""Reactive IDM traffic (navhard stage-2 scoring's main cost): today's module against the same
module at a baseline git revision, run in the same process on the same scenes and ego plans.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/reactive_traffic.py [--scenes 40]
    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/reactive_traffic.py --world data --split navhard
    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/reactive_traffic.py --world data --groups 5

The baseline (`--baseline-rev`, default 82bb020: footprints built for every agent and step,
boxes through numpy, no geometry memo) is read with `git show` and loaded as its own module, so
the two are timed on identical inputs; the benchmark also checks that both give the same agent
boxes, bit for bit. Scenes: hand-built (benchmarks/evaluate.py's: a straight road with a
junction, 12 vehicles on three lanes, a cone) or, with `--world`, a workspace's metric cache of
that split (a generated navhard has curves and junctions). Ego plans per scene: the PDM-Closed
reference, the logged human and a constant-velocity plan; with `--groups N`, instead, the calls
`flowdrive evaluate` makes on the split's first N two-stage groups for a constant-velocity
plan, in its order (the scenes of a group share their vehicles, which the module's geometry
memo exploits; it is emptied after the warm-up). Times are CPU seconds of one process with
numpy/BLAS threads pinned to 1 ("per core").
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import importlib.util  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from types import ModuleType  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # the hand-built scenes live with the tests (tests/worlds/)

from flowdrive_pipeline.metric_cache.cache import MetricCache  # noqa: E402
from flowdrive_pipeline.metrics import reactive_traffic  # noqa: E402
from flowdrive_pipeline.metrics.epdms import scene_references  # noqa: E402
from flowdrive_pipeline.navsim.map_api import MapAPI  # noqa: E402
from flowdrive_pipeline.pdm.simulation import (  # noqa: E402
    initial_state_array,
    simulate_lqr_bicycle,
)

MODULE = "flowdrive_pipeline/metrics/reactive_traffic.py"
Case = tuple[MetricCache, MapAPI, np.ndarray]  # cache, map, ego states (41, 11)


def baseline_module(rev: str) -> ModuleType:
    """reactive_traffic.py as of git revision `rev`, imported under another name."""
    shown = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:{MODULE}"],
                           capture_output=True, text=True)  # fmt: skip
    if shown.returncode != 0:  # e.g. a shallow clone without that commit
        sys.exit(f"git show {rev}:{MODULE}: {shown.stderr.strip()} (pass --baseline-rev)")
    source = shown.stdout
    # its own memo key: map rails are cached on the MapAPI, and the two must not share them
    key = '"reactive_traffic.map_rails"'
    assert key in source, f"{rev}: no {key} memo key to rename"
    source = source.replace(key, '"reactive_traffic_baseline.map_rails"')
    spec = importlib.util.spec_from_loader("reactive_traffic_baseline", loader=None)
    module = importlib.util.module_from_spec(spec)  # type: ignore[arg-type]
    sys.modules[module.__name__] = module  # dataclasses resolve their module by name
    exec(compile(source, f"{rev}:{MODULE}", "exec"), module.__dict__)
    return module


def ego_plans(cache: MetricCache, map_api: MapAPI) -> list[Case]:
    """PDM-Closed, the human and constant velocity, simulated as the scorer does."""
    speed = float(np.hypot(cache.ego_state[3], cache.ego_state[4]))
    t = np.arange(1, 9) * 0.5
    constant = np.stack([speed * t, np.zeros(8), np.zeros(8)], 1)  # (8, 3)
    refs = scene_references(cache, constant[None])  # (3, 41, 3): PDM, agent, human
    states = simulate_lqr_bicycle(refs, initial_state_array(cache.ego_state))  # (3, 41, 11)
    return [(cache, map_api, s) for s in states]


def hand_built(n: int) -> list[Case]:
    """benchmarks/evaluate.py's scenes: the straight road, 12 vehicles on three lanes, a cone."""
    from benchmarks.evaluate import make_caches
    from tests.worlds.straight_road import straight_road_map

    road = straight_road_map()
    return [case for cache in make_caches(n) for case in ego_plans(cache, road)]


def from_world(root: Path, split: str, n: int) -> list[Case]:
    from flowdrive_pipeline.metric_cache.cache import MetricCacheStore
    from flowdrive_pipeline.navsim.maps import load_map_cached
    from flowdrive_pipeline.workspace import Workspace

    ws = Workspace.at(root)
    store = MetricCacheStore(ws.metric_cache_dir(split))
    caches = store.load_many(sorted(store.tokens())[:n])
    if not caches:
        sys.exit(f"{ws.metric_cache_dir(split)}: no metric cache (run flowdrive cache first)")
    cases: list[Case] = []
    for cache in caches.values():
        cases += ego_plans(cache, load_map_cached(ws, cache.map_name))
    return cases


def from_groups(root: Path, split: str, n: int) -> list[Case]:
    """The calls `flowdrive evaluate` makes on the split's first n two-stage groups for a
    constant-velocity plan, in its order: per token the plan's reactive traffic, and for the
    two stage-1 tokens the human's too (navsim's human filter)."""
    from flowdrive_pipeline.metric_cache.cache import MetricCacheStore
    from flowdrive_pipeline.metrics.two_stage_evaluate import two_stage_split
    from flowdrive_pipeline.navsim.maps import load_map_cached
    from flowdrive_pipeline.workspace import Workspace

    ws = Workspace.at(root)
    spec = two_stage_split(ws, split)
    if spec is None:
        sys.exit(f"{root}: {split} is not a two-stage split (no reactive_all_mapping)")
    store = MetricCacheStore(ws.metric_cache_dir(split))
    cases: list[Case] = []
    for now, prev, pairs in list(spec.reactive_all_mapping)[:n]:
        tokens = [now, prev, *(t for pair in pairs for t in pair)]
        caches = store.load_many(tokens)
        for token in tokens:
            cache = caches[token]
            _, agent, human = ego_plans(cache, load_map_cached(ws, cache.map_name))
            cases += [agent, human] if token in (now, prev) else [agent]
    return cases


def forget_geometries(module: ModuleType, cases: list[Case]) -> None:
    """Empty the geometry memo of each map (the warm-up filled it), where the module has one."""
    for _, map_api, _ in cases:
        memo = getattr(module.map_rails(map_api), "memo", None)
        if memo is not None:
            memo.clear()


def timed(module: ModuleType, cases: list[Case]) -> tuple[float, list[np.ndarray]]:
    start = time.process_time()
    boxes = [module.reactive_agent_boxes(c, m, s) for c, m, s in cases]
    return time.process_time() - start, boxes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=40)
    parser.add_argument("--world", type=Path, help="a workspace with a metric cache")
    parser.add_argument("--split", default="navhard")
    parser.add_argument("--groups", type=int, help="with --world: evaluate's calls, N groups")
    parser.add_argument("--baseline-rev", default="82bb020")
    args = parser.parse_args()
    if args.world is not None and args.groups:
        cases = from_groups(args.world, args.split, args.groups)
    elif args.world is not None:
        cases = from_world(args.world, args.split, args.scenes)
    else:
        cases = hand_built(args.scenes)
    baseline = baseline_module(args.baseline_rev)
    timed(reactive_traffic, cases[:3])  # warm (map rails are built once per map)
    timed(baseline, cases[:3])
    forget_geometries(reactive_traffic, cases)
    ours_s, ours = timed(reactive_traffic, cases)
    base_s, base = timed(baseline, cases)
    same = all(np.array_equal(a, b, equal_nan=True) for a, b in zip(ours, base, strict=True))
    ms, base_ms = ours_s / len(cases) * 1e3, base_s / len(cases) * 1e3
    where = f"{args.world}/{args.split}" if args.world else "hand-built"
    if args.world is not None and args.groups:
        where += f", evaluate's calls on {args.groups} groups"
    print(
        f"reactive traffic ({where}, {len(cases)} ego plans): {ms:6.1f} ms per plan per core   "
        f"baseline {args.baseline_rev} {base_ms:6.1f} ms   ratio {base_ms / ms:4.2f}x   "
        f"identical boxes: {same}"
    )


if __name__ == "__main__":
    main()
