"""Where generated assets (shape meshes, texture tiles) are cached on disk."""
from __future__ import annotations

import hashlib
import os
from functools import cache
from pathlib import Path


def cache_root() -> Path:
    """``$VIMAGEN_CACHE``, default ``~/.cache/vimagen``."""
    return Path(os.environ.get("VIMAGEN_CACHE") or Path.home() / ".cache" / "vimagen")


def asset_dir(kind: str, version: int, source: str) -> Path:
    """``cache_root()`` + ``/assets/v<version>-<hash>/<kind>``, where the hash is of the generating module's source
    file, so a changed drawing never meets files older code left behind."""
    return cache_root() / "assets" / f"v{version}-{_digest(source)}" / kind


@cache
def _digest(source: str) -> str:
    """The source file's hash, read once per process: the module that asks has been loaded from it already (every
    texture and shape lookup asks, and reading and hashing the file each time was a few percent of an episode)."""
    return hashlib.sha256(Path(source).read_bytes()).hexdigest()[:12]
