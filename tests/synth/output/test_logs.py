from __future__ import annotations

import numpy as np

from flowdrive_pipeline.synth.map.town import build_network
from flowdrive_pipeline.synth.output.logs import driving_command, token


def test_tokens_are_16_hex_and_deterministic() -> None:
    assert token(0, "log", 3) == token(0, "log", 3) != token(0, "log", 4)
    assert len(token("x")) == 16 and int(token("x"), 16) >= 0


def test_driving_command_from_the_route_20_m_ahead() -> None:
    network = build_network("us-ma-boston")
    for turn, expected in (
        ("left", [1, 0, 0, 0]),
        ("right", [0, 0, 1, 0]),
        ("straight", [0, 1, 0, 0]),
    ):
        conn = next(c for c in network.connectors if c.turn == turn)
        lane = network.segments[conn.predecessors[0]]
        s = lane.line.length - 8.0  # 8 m before the junction: 20 m ahead is inside the turn
        pose = lane.line.pose_at(s)
        chain = [(lane.fid, -s), (conn.fid, 8.0), (conn.successors[0], 8.0 + conn.line.length)]
        assert driving_command(chain, network, pose) == expected, turn
    assert np.sum(expected) == 1
