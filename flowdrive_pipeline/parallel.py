"""Run per-item work on a local process pool (default), in-process, or on a Ray cluster.

Every stage that maps over scenes (cache, fields, evaluate, sweep) goes through `run_items`, so a
per-item failure is recorded with its reason and the stage goes on; `check_failure_rate` fails
the stage only above its configured rate.

    for outcome in run_items(build_sample, tokens, backend="process", workers=2, desc="cache"):
        if outcome.ok: write(outcome.item, outcome.value)
"""

from __future__ import annotations

import itertools
import multiprocessing as mp
import os
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from typing import Any, Literal

from tqdm import tqdm

from flowdrive_pipeline.errors import ConfigError, FlowdriveError, StageFailed
from flowdrive_pipeline.parent_death import exit_with_stage

Backend = Literal["process", "serial", "ray"]
BACKENDS: tuple[str, ...] = ("process", "serial", "ray")
# Items submitted ahead per worker: enough to keep workers busy while results are written,
# few enough that a split's items and results are never all held at once.
IN_FLIGHT_PER_WORKER = 4
# ... and of items that are batches of scenes (navsim.scene_refs): one running and one waiting,
# as each result holds a batch of samples.
BATCHES_IN_FLIGHT = 2

# Failures of a single item caused by its data: a `FlowdriveError` (readers raise `DataError`
# naming the file) or an OSError reading it. Anything else (ValueError, TypeError, IndexError:
# a shape mismatch, a bad index) is a bug and propagates, so it is fixed, not recorded.
ITEM_ERRORS: tuple[type[BaseException], ...] = (FlowdriveError, OSError)


@dataclass(frozen=True)
class Outcome:
    item: Any
    value: Any = None
    error: str | None = None

    @property
    def ok(self) -> bool:
        return self.error is None


def item_error(exc: BaseException) -> str:
    """The reason recorded for an item that raised one of `ITEM_ERRORS`."""
    return f"{type(exc).__name__}: {exc}"


def _call(fn: Callable[[Any], Any], item: Any) -> Outcome:
    try:
        return Outcome(item, fn(item))
    except ITEM_ERRORS as exc:
        return Outcome(item, error=item_error(exc))


def default_workers() -> int:
    return max(1, (os.cpu_count() or 1))


def run_items(
    fn: Callable[[Any], Any],
    items: Sequence[Any],
    *,
    backend: str = "process",
    workers: int | None = None,
    desc: str = "",
    ray_address: str | None = None,
    progress: bool = True,
    size: Callable[[Any], int] | None = None,
    in_flight_per_worker: int = IN_FLIGHT_PER_WORKER,
) -> Iterator[Outcome]:
    """Yield one `Outcome` per item (in completion order for pools). `fn` must be picklable.
    With `size` (the scenes of an item, when an item is a batch of them) the bar counts
    scenes; items holding many results may lower `in_flight_per_worker`."""
    if backend not in BACKENDS:
        raise ConfigError(f"unknown backend {backend!r}; choose one of {', '.join(BACKENDS)}")
    workers = workers or default_workers()
    count = size or _one
    total = sum(map(size, items)) if size else len(items)
    bar = tqdm(total=total, desc=desc, disable=not progress, unit="scene" if size else "item")
    try:
        if backend == "serial" or workers == 1 or len(items) <= 1:
            stream: Iterable[Outcome] = (_call(fn, item) for item in items)
        elif backend == "process":
            stream = _pool_stream(fn, items, workers, in_flight_per_worker)
        else:
            stream = _ray_stream(fn, items, ray_address, in_flight_per_worker)
        for outcome in stream:
            bar.update(count(outcome.item))
            yield outcome
    finally:
        bar.close()


def _one(item: Any) -> int:
    del item
    return 1


def _pool_stream(fn: Callable[[Any], Any], items: Sequence[Any], workers: int,
                 in_flight_per_worker: int) -> Iterator[Outcome]:
    # forkserver, not fork: forking a process that holds torch/OpenMP threads can deadlock.
    # ProcessPoolExecutor (not mp.Pool) so a dead worker raises BrokenProcessPool, never hangs.
    # Workers (and the forkserver) exit when this process dies: parent_death.py.
    ctx = mp.get_context("forkserver" if os.name == "posix" else "spawn")
    if os.name == "posix":
        ctx.set_forkserver_preload(["__main__", "flowdrive_pipeline._forkserver_init"])
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=exit_with_stage,
                             initargs=(os.getpid(),)) as pool:
        todo = iter(items)
        pending: set[Future] = set()
        while True:
            # at most in_flight_per_worker items per worker submitted: a finished future is
            # dropped once yielded, so memory holds a window of results, not the split's
            pending.update(pool.submit(_call, fn, item) for item in
                           itertools.islice(todo, workers * in_flight_per_worker - len(pending)))
            if not pending:
                return
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                yield future.result()


def _ray_stream(
    fn: Callable[[Any], Any], items: Sequence[Any], address: str | None, in_flight_per_worker: int
) -> Iterator[Outcome]:
    try:
        import ray
    except ImportError as exc:
        raise ConfigError("--backend ray needs the optional extra: pip install '.[ray]'") from exc
    if not ray.is_initialized():
        ray.init(address=address, include_dashboard=False, log_to_driver=False)
    remote = ray.remote(_call)
    fn_ref = ray.put(fn)
    # a bounded window of tasks (their items and results live in the object store until taken)
    window = max(1, int(ray.cluster_resources().get("CPU", 1))) * in_flight_per_worker
    todo = iter(items)
    pending = [remote.remote(fn_ref, item) for item in itertools.islice(todo, window)]
    while pending:
        done, pending = ray.wait(pending, num_returns=1)
        pending += [remote.remote(fn_ref, item) for item in itertools.islice(todo, 1)]
        yield ray.get(done[0])


def check_failure_rate(stage: str, failures: dict[str, str], total: int, max_rate: float) -> None:
    """Raise `StageFailed` when more than `max_rate` of `total` items failed."""
    if total == 0 or not failures:
        return
    rate = len(failures) / total
    if rate > max_rate:
        first = next(iter(failures.items()))
        raise StageFailed(
            f"{stage}: {len(failures)}/{total} items failed ({rate:.1%} > {max_rate:.1%}); "
            f"first: {first[0]}: {first[1]}"
        )
