"""`flowdrive train` arguments: --seeds and the held-out validation split."""

from __future__ import annotations

import pytest

from flowdrive_pipeline.errors import ConfigError
from flowdrive_pipeline.train.command import parse_seeds
from flowdrive_pipeline.train.data import split_held_out
from tests.model.fakes import FakeCache


def test_seeds_take_several_values() -> None:
    assert parse_seeds([0], ["1", "2"]) == [0, 1, 2]
    assert parse_seeds([3, 3], []) == [3]
    assert parse_seeds(None, []) == []


@pytest.mark.parametrize("extra", [["--epoch", "3"], ["x"]])
def test_other_extra_arguments_are_refused(extra: list[str]) -> None:
    with pytest.raises(ConfigError, match="unexpected argument"):
        parse_seeds([0], extra)


def test_held_out_part_is_blocks_of_rows_and_does_not_move_with_the_seed() -> None:
    data = FakeCache(40)
    train, val = split_held_out(data, 0.25, block=10)
    assert len(val.indices) == 10 and len(train.indices) == 30
    assert val.indices == list(range(val.indices[0], val.indices[0] + 10))  # one block
    assert not set(train.indices) & set(val.indices)
    assert split_held_out(data, 0.25, block=10)[1].indices == val.indices  # seed-independent


def test_a_small_split_holds_out_exactly_its_fraction() -> None:
    train, val = split_held_out(FakeCache(13), 0.1, block=10)
    assert len(val.indices) == 1 and len(train.indices) == 12
