"""Simulation cost of the interactive scenarios: `simulate_log` with the default scenario rates
against the same simulation with every scenario off, in the same run (no sensors, one process).

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/synth_scenarios.py [--logs 8] [--frames 60]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from flowdrive_pipeline.navsim.scene import MAP_LOCATIONS
from flowdrive_pipeline.synth.map.town import build_network
from flowdrive_pipeline.synth.traffic.scenarios.state import ScenarioRates
from flowdrive_pipeline.synth.traffic.world import simulate_log

OFF = ScenarioRates(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0)


def seconds_per_log(rates: ScenarioRates, logs: int, frames: int) -> float:
    start = time.perf_counter()
    for k in range(logs):
        network = build_network(MAP_LOCATIONS[k % len(MAP_LOCATIONS)])
        simulate_log(network, np.random.default_rng([0, k]), frames, rates=rates)
    return (time.perf_counter() - start) / logs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--logs", type=int, default=8)
    parser.add_argument("--frames", type=int, default=60)
    args = parser.parse_args()
    for location in MAP_LOCATIONS:
        build_network(location)
    scenes = args.frames - 13
    off = seconds_per_log(OFF, args.logs, args.frames)
    on = seconds_per_log(ScenarioRates(), args.logs, args.frames)
    print(f"{'simulation (no sensors)':<28} {'s/log':>8} {'scenes/s':>9} {'ratio':>7}")
    print(f"{'scenarios off (baseline)':<28} {off:>8.2f} {scenes / off:>9.1f} {1.0:>7.2f}")
    print(f"{'scenarios on (defaults)':<28} {on:>8.2f} {scenes / on:>9.1f} {off / on:>7.2f}")


if __name__ == "__main__":
    main()
