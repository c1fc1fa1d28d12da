"""The runner settings shared by every stage that maps work items over a backend.

`cache`, `fields` and `evaluate` (and `score-vocab`) each extend `RunnerConfig`, so the four
settings that say how the work runs (not what it produces) are declared, validated and handed to
`parallel.run_items` in one place. Stage-specific defaults stay in `stages/<stage>.toml`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from flowdrive_pipeline.config import check_numbers
from flowdrive_pipeline.errors import ConfigError
from flowdrive_pipeline.parallel import BACKENDS, check_failure_rate, run_items

# Settings that change how a stage runs, not what it writes (kept out of fingerprints).
RUNNER_PARAMS: tuple[str, ...] = ("backend", "workers", "ray_address", "max_failure_rate")


@dataclass
class RunnerConfig:
    """Fields inherited by a stage config; a subclass may redeclare a default."""

    backend: str = "process"  # process, serial or ray
    workers: int = 0  # worker processes; 0 = all cores
    ray_address: str = ""  # Ray cluster address for backend ray ("" = local)
    max_failure_rate: float = 0.1  # the stage fails when more items than this fraction fail

    def validate_runner(self, stage: str) -> None:
        check_numbers(self, stage)  # every number of the stage config is finite
        if self.backend not in BACKENDS:
            raise ConfigError(f"{stage}: backend must be one of {', '.join(BACKENDS)}, "
                              f"got {self.backend!r}")  # fmt: skip
        if self.workers < 0:
            raise ConfigError(f"{stage}: workers must be >= 0, got {self.workers}")
        if not 0.0 <= self.max_failure_rate <= 1.0:
            raise ConfigError(f"{stage}: max_failure_rate must be in [0, 1], "
                              f"got {self.max_failure_rate}")  # fmt: skip

    def run_kwargs(self, desc: str, progress: bool = True) -> dict[str, Any]:
        """Keyword arguments of `parallel.run_items` for this runner."""
        return {"backend": self.backend, "workers": self.workers or None, "desc": desc,
                "ray_address": self.ray_address or None, "progress": progress}  # fmt: skip

    def run(self, fn: Any, items: Any, desc: str, progress: bool = True) -> Any:
        """`parallel.run_items(fn, items)` on this runner."""
        return run_items(fn, items, **self.run_kwargs(desc, progress))

    def check_failures(self, stage: str, failures: dict[str, str], total: int) -> None:
        check_failure_rate(stage, failures, total, self.max_failure_rate)
