"""Drop noise: the detector misses objects."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from .base import Detection, Detector


class DropNoise:
    """`drop` noise. Each of `inner`'s detections is left out with probability `level`.

    Args:
        inner: the detector whose detections are thinned.
        level: probability of missing a detection, in [0, 1].
        rng: the generator that every draw comes from.
    """

    kind = "drop"

    def __init__(self, inner: Detector, level: float, rng: np.random.Generator):
        if not 0 <= level <= 1:
            raise ValueError(f"drop probability must be in [0, 1] (got {level})")
        self.inner, self.level, self.rng = inner, float(level), rng

    def detect(self, segm: np.ndarray, objects: Iterable[int]) -> list[Detection]:
        found = self.inner.detect(segm, objects)
        if self.level == 0:
            return found
        keep = self.rng.random(len(found)) >= self.level
        return [det for det, k in zip(found, keep) if k]
