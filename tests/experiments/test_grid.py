from __future__ import annotations

import pytest

from flowdrive_pipeline.errors import ConfigError
from flowdrive_pipeline.experiments.grid import grid_points, parse_grid, point_label


def test_paper_sweep_grid() -> None:
    grid = parse_grid(["--sigma", "10", "20", "40", "--eta", "1", "0.5"])
    assert grid == {"sigma": [10, 20, 40], "eta": [1, 0.5], "k_lat": [1.0], "k_lon": [10.0]}
    points = grid_points(grid)
    assert len(points) == 6
    assert points[1] == {"sigma": 10, "eta": 0.5, "k_lat": 1.0, "k_lon": 10.0}
    assert point_label(points[1]) == "s10-e0.5-klat1-klon10"


def test_bad_grids() -> None:
    with pytest.raises(ConfigError, match="not a number"):
        parse_grid(["--sigma", "ten"])
    with pytest.raises(ConfigError, match="unexpected argument"):
        parse_grid(["10"])
    with pytest.raises(ConfigError, match="at least one value"):
        parse_grid(["--sigma", "--eta", "1"])
