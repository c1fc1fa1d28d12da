"""Checkpoints that describe themselves (nanoGPT): model, optimizer, scheduler, RNG, step, config.

Everything is stored as tensors, numbers, strings, lists and dicts so that loading works with
`torch.load(weights_only=True)`: nothing from a checkpoint file is executed.
"""

from __future__ import annotations

import pickle
import random
from pathlib import Path
from typing import Any

import numpy as np
import torch

from flowdrive_pipeline import atomic
from flowdrive_pipeline.errors import DataError


def rng_state() -> dict[str, Any]:
    """Python, numpy and torch RNG states in weights_only-loadable types."""
    np_state = np.random.get_state()
    state: dict[str, Any] = {
        "python": list(random.getstate()[1]) + [random.getstate()[2] or 0],
        "python_version": random.getstate()[0],
        "numpy_keys": torch.from_numpy(np_state[1].astype(np.int64)),
        "numpy_pos": int(np_state[2]),
        "torch": torch.get_rng_state(),
    }
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def restore_rng(state: dict[str, Any]) -> None:
    internal = tuple(int(v) for v in state["python"][:-1])
    gauss = state["python"][-1] or None
    random.setstate((state["python_version"], internal, gauss))
    keys = state["numpy_keys"].numpy().astype(np.uint32)
    np.random.set_state(("MT19937", keys, state["numpy_pos"], 0, 0.0))
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def save_checkpoint(path: Path, **parts: Any) -> None:
    """Atomically write {model, optimizer, scheduler, rng, step, epoch, config, ...}."""
    with atomic.atomic_path(path) as tmp:
        torch.save(parts, tmp)


def load_checkpoint(path: Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    if not path.exists():
        raise DataError(path, "checkpoint not found (train first, or check --run)")
    try:
        return torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as exc:  # weights_only refused a global: nothing was run
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else "unsafe content"
        raise DataError(path, f"refused: not a plain weights checkpoint ({first[:160]})") from exc
    except (RuntimeError, EOFError, OSError) as exc:  # truncated or not a torch file
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise DataError(path, f"unreadable checkpoint, truncated or not a torch file "
                              f"({first[:160]})") from exc
