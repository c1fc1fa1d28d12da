"""One writer per artifact folder: an advisory lock file held while a stage writes it.

    with store_lock(workspace.cache_dir("navtrain"), "cache navtrain"):
        ...  # a second `flowdrive cache --split navtrain` now exits with StoreLocked

`fcntl.flock` on `<folder>/.lock`: the kernel releases it when the holder exits, however it
exits (SIGKILL included), so a stale lock never blocks the next run. The file holds the
holder's pid for the message. Where `fcntl` is missing (Windows) no lock is taken.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from flowdrive_pipeline.errors import StoreLocked

LOCK_NAME = ".lock"

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX
    fcntl = None  # type: ignore[assignment]


@contextmanager
def store_lock(folder: str | Path, what: str) -> Iterator[None]:
    """Hold the folder's lock for the block; `StoreLocked` when another process holds it."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    if fcntl is None:  # pragma: no cover
        yield
        return
    path = folder / LOCK_NAME
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
            raise StoreLocked(f"{folder}: another flowdrive process (pid {holder}) is writing "
                              f"this store ({what}); wait for it to finish, then rerun") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, str(os.getpid()).encode(), 0)
        yield
    finally:
        os.close(fd)  # closing the descriptor releases the lock
