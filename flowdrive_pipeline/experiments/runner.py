"""Execute steps in dependency order, skipping current ones; in-process, on a pool or on Ray.

A step starts once all its dependencies finished; its status is checked then (so it sees the
fingerprints its inputs have now). Independent steps (the points of a sweep, the seeds of a run)
run side by side with `workers` > 1: a local process pool in which each worker holds one GPU when
there are GPUs, or Ray tasks that ask for one GPU each (`backend="ray"`). A step that fails with
a `FlowdriveError` is recorded with its reason and blocks only what depends on it. A step killed
mid-way leaves no record, so the next run redoes exactly that step.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from flowdrive_pipeline.errors import ConfigError, FlowdriveError
from flowdrive_pipeline.experiments.steps import Action, Step, status_of, step_inputs
from flowdrive_pipeline.experiments.steps import write_record as write_step_record


@dataclass
class StepOutcome:
    state: str  # "skipped" (was current), "done", "failed", "blocked"
    wall_s: float = 0.0
    reason: str = ""


def run_action(action: Action) -> tuple[float, str]:
    """Run one step's action; (wall seconds, error or "")."""
    start = time.perf_counter()
    try:
        action()
    except FlowdriveError as exc:
        return time.perf_counter() - start, f"{type(exc).__name__}: {exc}"
    return time.perf_counter() - start, ""


def _claim_gpu(queue: Any) -> None:
    os.environ["CUDA_VISIBLE_DEVICES"] = queue.get()


def gpu_count() -> int:
    try:
        import torch
    except ImportError:
        return 0
    return torch.cuda.device_count()


def shared_store(step: Step) -> Path | None:
    """The folder a step locks for its whole run when sibling steps write there too: every
    evaluation of a run goes to its eval/ folder (one manifest), so a second one started beside
    the first would fail (StoreLocked). None for a step with a store of its own."""
    return step.output.parent if step.stage == "evaluate" else None


class Scheduler:
    """Keeps track of which steps are finished and which may start."""

    def __init__(self, steps: list[Step], on_update: Callable[[dict], None] | None) -> None:
        self.steps = {s.id: s for s in steps}
        self.outcomes: dict[str, StepOutcome] = {}
        self.running: set[str] = set()
        self.on_update = on_update or (lambda outcomes: None)

    def ready(self) -> list[Step]:
        """Steps whose inputs are finished, at most one per shared store (`shared_store`) and
        none whose store a running step holds: all of them may start side by side."""
        out = []
        held = {shared_store(self.steps[sid]) for sid in self.running}
        for sid, step in self.steps.items():
            if sid in self.outcomes or sid in self.running:
                continue
            failed = [d for d in step.deps if self.outcomes.get(d, StepOutcome("")).state
                      in ("failed", "blocked")]  # fmt: skip
            if failed:
                self.finish(sid, StepOutcome("blocked", reason=f"{failed[0]} failed"))
            elif all(d in self.outcomes for d in step.deps):
                store = shared_store(step)
                if store is None or store not in held:
                    out.append(step)
                    held.add(store)
        return out

    def inputs(self, step: Step) -> dict[str, str | None]:
        return step_inputs(step, self.steps)

    def needs_work(self, step: Step) -> bool:
        if status_of(step, self.inputs(step), {}).state == "current":
            self.finish(step.id, StepOutcome("skipped"))
            return False
        return True

    def finish(self, sid: str, outcome: StepOutcome) -> None:
        self.running.discard(sid)
        if outcome.state == "done":
            step = self.steps[sid]
            write_step_record(step, self.inputs(step), outcome.wall_s)
        self.outcomes[sid] = outcome
        self.on_update(self.outcomes)

    @property
    def complete(self) -> bool:
        return len(self.outcomes) == len(self.steps)


def _outcome(result: tuple[float, str]) -> StepOutcome:
    wall, error = result
    return StepOutcome("failed" if error else "done", wall, error)


def execute(
    steps: list[Step], *, workers: int = 1, backend: str = "process",
    address: str | None = None, on_update: Callable[[dict], None] | None = None,
) -> dict[str, StepOutcome]:  # fmt: skip
    """Run every step that is not current; returns each step's outcome by id."""
    if backend not in ("process", "ray"):
        raise ConfigError(f"unknown backend {backend!r}; choose process or ray")
    scheduler = Scheduler(steps, on_update)
    if backend == "ray":
        _run_ray(scheduler, address)
    elif workers <= 1:
        # the first ready step in plan order, re-chosen after each one: a point's train ->
        # predict -> evaluate finish before the next point starts, so a kill loses one step
        while not scheduler.complete:
            ready = scheduler.ready()
            if ready and scheduler.needs_work(ready[0]):
                scheduler.finish(ready[0].id, _outcome(run_action(ready[0].action)))
    else:
        _run_pool(scheduler, workers)
    return scheduler.outcomes


def _run_pool(scheduler: Scheduler, workers: int) -> None:
    # forkserver, as flowdrive_pipeline/parallel.py: forking a torch process can deadlock
    ctx = mp.get_context("forkserver" if os.name == "posix" else "spawn")
    gpus = gpu_count()
    queue = ctx.Queue()
    for i in range(workers):
        queue.put(str(i) if i < gpus else "")  # one GPU per worker; the rest run on CPU
    with ProcessPoolExecutor(workers, mp_context=ctx, initializer=_claim_gpu,
                             initargs=(queue,)) as pool:  # fmt: skip
        futures: dict[Future, str] = {}
        while not scheduler.complete:
            for step in scheduler.ready():
                if len(futures) < workers and scheduler.needs_work(step):
                    scheduler.running.add(step.id)
                    futures[pool.submit(run_action, step.action)] = step.id
            if not futures:
                continue
            done, _ = wait(futures, return_when=FIRST_COMPLETED)
            for future in done:
                scheduler.finish(futures.pop(future), _outcome(future.result()))


def _run_ray(scheduler: Scheduler, address: str | None) -> None:
    try:
        import ray
    except ImportError as exc:
        raise ConfigError("--backend ray needs the optional extra: pip install '.[ray]'") from exc
    if not ray.is_initialized():
        ray.init(address=address, include_dashboard=False, log_to_driver=True)
    gpus = ray.cluster_resources().get("GPU", 0)
    remote = ray.remote(run_action)
    pending: dict[Any, str] = {}
    while not scheduler.complete:
        for step in scheduler.ready():
            if scheduler.needs_work(step):
                scheduler.running.add(step.id)
                options = {"num_gpus": 1} if step.gpu and gpus else {}
                pending[remote.options(**options).remote(step.action)] = step.id
        if pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            scheduler.finish(pending.pop(done[0]), _outcome(ray.get(done[0])))
