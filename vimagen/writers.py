"""The house's writers: every file and directory the project writes appears complete or not at all.

Each is written under a hidden temporary sibling, ``.<name>.tmp-<pid>``, and renamed into place when the block ends
without error; on an error (or Ctrl-C) the temporary is removed. The name is this process's own, so parallel
workers never share one and a user's ``X.tmp`` is never touched; `vimagen.cliutil` and the resumable commands know
the pattern (`TEMP_NAME`) and remove what a killed process left.
"""

from __future__ import annotations

import json
import os
import re
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

TEMP_NAME = re.compile(r"\.(?P<name>.+)\.tmp-(?P<pid>\d+)")  # temp_name's names; `name` is the target's


def temp_glob(name: str = "*", pid: int | str = "*") -> str:
    """The glob of temp_name's names: every target's, `name`'s or one process's (what a killed writer left)."""
    return f".{name}.tmp-{pid}"


TEMP_GLOB = temp_glob()  # what a killed writer leaves behind (see temp_name)


def temp_name(path: str | os.PathLike) -> Path:
    """Where `path` is written before it is renamed into place (hidden, unique per process)."""
    path = Path(path)
    return path.with_name(temp_glob(path.name, os.getpid()))


def meant(path: str) -> str:
    """The path a temporary stands for (`dir/.name.tmp-<pid>` -> `dir/name`); any other path as it is. What an
    error message names: the file the user asked for, not its temporary."""
    head, sep, name = str(path).rpartition("/")
    temp = TEMP_NAME.fullmatch(name)
    return head + sep + temp["name"] if temp else str(path)


@contextmanager
def atomic_path(path: str | os.PathLike, *, fsync: bool = False) -> Iterator[Path]:
    """Yield the temporary path to write `path` through (for writers that take a path: savefig, ParquetWriter);
    it is renamed onto `path` (replacing a file there) when the block ends without error, removed otherwise."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_name(path)
    try:
        yield tmp
        if fsync:
            with open(tmp, "rb") as f:
                os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)  # one call: no window between a test and the removal


def write_bytes_atomic(path: str | os.PathLike, data: bytes, *, fsync: bool = False) -> None:
    """Write `data` to `path`; with `fsync`, on the disk before the rename (a shard that came over the network)."""
    with atomic_path(path, fsync=fsync) as tmp:
        tmp.write_bytes(data)


def write_text_atomic(path: str | os.PathLike, text: str) -> bool:
    """Write `text` to `path` unless the file already holds exactly that: nothing is written when nothing changed
    (a finished dataset on read-only storage stays readable). Returns whether it wrote."""
    path = Path(path)
    try:
        if path.read_text() == text:
            return False
    except (OSError, UnicodeDecodeError):
        pass
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return True


def write_json_atomic(path: str | os.PathLike, data) -> bool:
    return write_text_atomic(path, json.dumps(data, indent=2, sort_keys=True) + "\n")


@contextmanager
def atomic_dir(out: str | os.PathLike) -> Iterator[Path]:
    """Yield a fresh temporary sibling directory to fill; it becomes `out` when the block ends without error and is
    removed otherwise. `out` must not exist, or be an empty directory (a placeholder made by the caller)."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_name(out)
    shutil.rmtree(tmp, ignore_errors=True)  # this pid's own leftover: a recycled pid of a killed run
    try:
        tmp.mkdir()
        yield tmp
        if out.is_dir() and not any(out.iterdir()):
            out.rmdir()
        os.replace(tmp, out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
