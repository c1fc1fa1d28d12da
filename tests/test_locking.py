"""`locking.store_lock`: one writer per folder, released with its holder."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from flowdrive_pipeline.errors import StoreLocked
from flowdrive_pipeline.locking import LOCK_NAME, store_lock


def test_second_holder_is_refused_with_the_first_holders_pid(tmp_path: Path) -> None:
    folder = tmp_path / "store"
    with store_lock(folder, "first"):
        assert (folder / LOCK_NAME).read_text() == str(os.getpid())
        with pytest.raises(StoreLocked, match=f"pid {os.getpid()}.*second"), \
                store_lock(folder, "second"):
            pass
    with store_lock(folder, "third"):  # released on exit
        pass


def test_a_killed_holder_leaves_no_stale_lock(tmp_path: Path) -> None:
    folder = tmp_path / "store"
    code = ("import os, signal; from flowdrive_pipeline.locking import store_lock\n"
            f"with store_lock({str(folder)!r}, 'killed'):\n"
            "    os.kill(os.getpid(), signal.SIGKILL)\n")
    result = subprocess.run([sys.executable, "-c", code], timeout=120)
    assert result.returncode != 0 and (folder / LOCK_NAME).exists()
    with store_lock(folder, "after the kill"):
        pass
