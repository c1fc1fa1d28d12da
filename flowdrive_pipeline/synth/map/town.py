"""A synthetic town: the road network of a nuPlan location (roads.py) with its nuPlan map
layers (layers.py) and the connector conflicts traffic yields on.

    network = build_network("us-nv-las-vegas-strip")
    network.map_api                                  # MapAPI of the nuPlan layers
"""

from __future__ import annotations

from functools import cache

import numpy as np

from flowdrive_pipeline.synth.map.layers import build_layers
from flowdrive_pipeline.synth.map.roads import (
    LAYOUTS,
    FidAllocator,
    RoadNetwork,
    add_connectors,
    add_lanes,
    connector_conflicts,
    grid_layout,
)


@cache
def build_network(location: str) -> RoadNetwork:
    """The town of a nuPlan location (deterministic; cached per process)."""
    if location not in LAYOUTS:
        raise ValueError(f"no synthetic town for map location {location!r}")
    nx, ny, spacing = LAYOUTS[location]
    junctions, roads = grid_layout(nx, ny, spacing)
    network = RoadNetwork(location, junctions, roads)
    # a carpark lot inside the block north-east of the first junction, far from every road
    cx, cy = 1.5 * spacing, 0.5 * spacing
    network.parking_lot = np.array([cx - 15.0, cy - 10.0, cx + 15.0, cy + 10.0])
    ids = FidAllocator()
    add_lanes(network, ids)
    groups = add_connectors(network, ids)
    network.map_api = build_layers(network, groups, ids)
    network.conflicts = connector_conflicts(network)
    return network
