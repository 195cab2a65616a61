"""Spurious noise: the detector reports an object that is not there."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from .base import Detection, Detector
from .vocabulary import Vocabulary

SPURIOUS_ID = -1


class SpuriousNoise:
    """`spurious` noise. With probability `level`, one extra box is added to an image's detections (at the end):
    the size of one of the real boxes (or 16x16 pixels when there is none), at a uniformly drawn place inside the
    image, named by a texture and a shape of `vocabulary` that no object of the scene has together.
    Its `obj_id` is negative (`SPURIOUS_ID`).

    Args:
        inner: the detector whose detections get the extra box.
        level: probability of one extra box per image, in [0, 1].
        rng: the generator that every draw comes from.
        vocabulary: the object names (by id) and the words to draw from.
    """

    kind = "spurious"

    def __init__(self, inner: Detector, level: float, rng: np.random.Generator, vocabulary: Vocabulary):
        if not 0 <= level <= 1:
            raise ValueError(f"spurious-box probability must be in [0, 1] (got {level})")
        self.inner, self.level, self.rng, self.vocabulary = inner, float(level), rng, vocabulary

    def detect(self, segm: np.ndarray, objects: Iterable[int]) -> list[Detection]:
        found = self.inner.detect(segm, objects)
        if self.level == 0 or self.rng.random() >= self.level:
            return found
        height, width = segm.shape
        if found:
            x1, y1, x2, y2 = found[int(self.rng.integers(len(found)))].box
            w, h = min(x2 - x1, width - 1), min(y2 - y1, height - 1)
        else:
            w, h = 16, 16
        left, top = int(self.rng.integers(0, width - w)), int(self.rng.integers(0, height - h))
        texture, shape = self.vocabulary.new_name(self.rng)
        return found + [Detection(SPURIOUS_ID, (left, top, left + w, top + h), texture, shape)]
