"""Silencing what C code prints: PyBullet writes banners straight to file descriptors 1 and 2."""
from __future__ import annotations

import contextlib
import os
import sys


@contextlib.contextmanager
def silenced(fd: int):
    """Send file descriptor `fd` (1: stdout, 2: stderr) to /dev/null for the block."""
    (sys.stdout if fd == 1 else sys.stderr).flush()
    saved = os.dup(fd)
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), fd)
            yield
    finally:
        os.dup2(saved, fd)
        os.close(saved)
