"""The lock of an output directory: one run writes it at a time, and readers can tell that one is writing.

`flock` on the directory itself, so the kernel releases it even when the run is killed with `kill -9`.
"""
from __future__ import annotations

import contextlib
import fcntl
import os
from pathlib import Path


@contextlib.contextmanager
def locked(out_dir: Path):
    """Hold an exclusive lock on the output directory (released by the kernel even on kill -9)."""
    fd = os.open(out_dir, os.O_RDONLY)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise ValueError(f"another vimagen run is writing to {out_dir}; wait for it to end") from None
        yield
    finally:
        os.close(fd)


def is_busy(path: Path) -> bool:
    """Whether a vimagen run holds the lock of directory `path` now (it is being written)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        return False
    except BlockingIOError:
        return True
    finally:
        os.close(fd)  # closing releases the shared lock, if taken
