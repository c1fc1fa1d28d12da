from __future__ import annotations

import pytest

from flowdrive_pipeline.errors import ConfigError, DataError, StageFailed
from flowdrive_pipeline.parallel import check_failure_rate, run_items


def square_or_fail(x: int) -> int:
    if x == 3:
        raise DataError(f"item{x}.pkl", "truncated")
    return x * x


def buggy(x: int) -> int:
    raise ZeroDivisionError("a bug, not a data problem")


@pytest.mark.parametrize("backend", ["serial", "process"])
def test_failures_are_recorded_and_the_rest_goes_on(backend: str) -> None:
    outcomes = list(
        run_items(square_or_fail, list(range(6)), backend=backend, workers=2, progress=False)
    )
    values = {o.item: o.value for o in outcomes if o.ok}
    failures = {o.item: o.error for o in outcomes if not o.ok}
    assert values == {0: 0, 1: 1, 2: 4, 4: 16, 5: 25}
    assert failures == {3: "DataError: item3.pkl: truncated"}


def test_bugs_propagate() -> None:
    with pytest.raises(ZeroDivisionError):
        list(run_items(buggy, [1, 2], backend="serial", progress=False))


def test_unknown_backend() -> None:
    with pytest.raises(ConfigError, match="unknown backend"):
        list(run_items(square_or_fail, [1], backend="threads"))


def test_failure_rate_threshold() -> None:
    check_failure_rate("cache", {"a": "x"}, total=10, max_rate=0.1)
    with pytest.raises(StageFailed, match="2/10 items failed"):
        check_failure_rate("cache", {"a": "x", "b": "y"}, total=10, max_rate=0.1)
