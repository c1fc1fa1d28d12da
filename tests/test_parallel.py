from __future__ import annotations

from collections.abc import Iterator, Sequence

import pytest

from flowdrive_pipeline.errors import ConfigError, DataError, StageFailed
from flowdrive_pipeline.parallel import IN_FLIGHT_PER_WORKER, check_failure_rate, run_items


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


def square(x: int) -> int:
    return x * x


class CountedItems(Sequence):
    """Items that count how many the runner has taken so far."""

    def __init__(self, n: int) -> None:
        self.n, self.taken = n, 0

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i):  # noqa: ANN001, ANN204 - the Sequence protocol
        return list(range(self.n))[i]

    def __iter__(self) -> Iterator[int]:
        for i in range(self.n):
            self.taken += 1
            yield i


def test_the_pool_takes_a_bounded_window_of_items() -> None:
    """A split's items are submitted as results come back, never all at once (each result
    of a cache item holds a sample's encoded arrays)."""
    items = CountedItems(40)
    ahead = [items.taken - k for k, _ in enumerate(
        run_items(square, items, backend="process", workers=2, progress=False), start=1)]
    assert items.taken == 40
    assert max(ahead) <= 2 * IN_FLIGHT_PER_WORKER


class RecordingBar:
    """Stands in for tqdm: the total it was given and the updates it got."""

    def __init__(self, total: int, **kwargs: object) -> None:
        self.total, self.unit, self.updates = total, kwargs.get("unit"), []
        BARS.append(self)

    def update(self, n: int) -> None:
        self.updates.append(n)

    def close(self) -> None:
        pass


BARS: list[RecordingBar] = []


def test_the_bar_counts_scenes_of_batch_items(monkeypatch: pytest.MonkeyPatch) -> None:
    """Items that are batches of scenes (`size`) move the bar by their scenes, not by one."""
    from flowdrive_pipeline import parallel

    monkeypatch.setattr(parallel, "tqdm", RecordingBar)
    BARS.clear()
    batches = [(1, 2, 3), (4,), (5, 6)]
    outcomes = list(run_items(sum, batches, backend="process", workers=2, size=len,
                              in_flight_per_worker=1))
    assert sorted(o.value for o in outcomes) == [4, 6, 11]
    (bar,) = BARS
    assert (bar.total, bar.unit, sorted(bar.updates)) == (6, "scene", [1, 2, 3])
