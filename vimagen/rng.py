"""Every random draw of an episode comes from one generator derived from (task, partition, seed)."""
from __future__ import annotations

import zlib

import numpy as np


def stable_hash(text: str) -> int:
    """A hash of `text` that is the same in every process (Python's hash() is salted)."""
    return zlib.crc32(text.encode("utf-8"))


def episode_rng(task: str, partition: str, seed: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([stable_hash(task), stable_hash(partition), int(seed)]))
