"""One exclusive lock per folder of work (a collection run, a benchmark run or cell).

``flock`` locks, non-blocking: a second process refuses at once instead of interleaving with the
first, and the kernel drops the lock when its holder dies, so a crash never leaves a stale lock.
"""

from __future__ import annotations

import fcntl
import os
from contextlib import contextmanager
from pathlib import Path


class FolderInUseError(RuntimeError):
    """Another live process holds the lock."""


@contextmanager
def folder_lock(path: Path, what: str, hint: str = "wait for it, or use another folder"):
    """Hold an exclusive lock on ``path`` (created if needed) for the ``with`` block."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    handle = open(path, "a+")
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        handle.close()
        raise FolderInUseError(f"{what} is in use by another process ({path} is locked); {hint}") from None
    try:
        handle.seek(0)
        handle.truncate()
        handle.write(f"{os.getpid()}\n")
        handle.flush()
        yield
    finally:
        fcntl.flock(handle, fcntl.LOCK_UN)
        handle.close()
