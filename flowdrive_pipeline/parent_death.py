"""Worker processes exit when the stage process that started them dies, SIGKILL included.

A `ProcessPoolExecutor` worker blocks on its call queue, whose write end it holds itself, so it
never sees the parent go; the forkserver (the workers' parent) waits for clients that never
come. Two guards:
- Linux: `prctl(PR_SET_PDEATHSIG, SIGKILL)` in the forkserver (via its preload module
  `flowdrive_pipeline._forkserver_init`) and in every worker: the kernel kills each when its
  parent dies, so the chain stage -> forkserver -> workers goes down together.
- Everywhere: a daemon thread in each worker that polls the stage's pid and exits the worker
  when it is gone.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading
import time

PR_SET_PDEATHSIG = 1  # linux/prctl.h
POLL_SECONDS = 0.5


def die_with_parent(sig: int = signal.SIGKILL) -> bool:
    """Ask the kernel to send `sig` to this process when its parent dies (Linux only).
    Returns whether the request was made."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        parent = os.getppid()
        if libc.prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0) != 0:
            return False
    except (OSError, AttributeError):
        return False
    if os.getppid() != parent:  # the parent died before the request took effect
        os._exit(1)
    return True


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by someone else (pid reused): treat as gone
        return False
    return True


def _watch(pid: int) -> None:
    while _alive(pid):
        time.sleep(POLL_SECONDS)
    os._exit(1)  # no cleanup: the stage that wanted this work is gone


def exit_with_stage(stage_pid: int) -> None:
    """Pool-worker initializer: exit when process `stage_pid` (the stage) is gone."""
    die_with_parent()
    threading.Thread(target=_watch, args=(stage_pid,), name="parent-watch", daemon=True).start()
