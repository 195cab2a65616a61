"""Label noise: the detector reads a wrong texture or shape word."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from .base import Detection, Detector
from .vocabulary import Vocabulary


class LabelNoise:
    """`label` noise. With probability `level`, a detection's texture word (or, with even odds, its shape word)
    is swapped for another word of `vocabulary` (the words the episode's scene shows, so the wrong name is a
    plausible one). Boxes are kept.

    Args:
        inner: the detector whose labels are perturbed.
        level: probability of a swapped word per detection, in [0, 1].
        rng: the generator that every draw comes from.
        vocabulary: the object names (by id) and the words to draw from.
    """

    kind = "label"

    def __init__(self, inner: Detector, level: float, rng: np.random.Generator, vocabulary: Vocabulary):
        if not 0 <= level <= 1:
            raise ValueError(f"label-swap probability must be in [0, 1] (got {level})")
        self.inner, self.level, self.rng, self.vocabulary = inner, float(level), rng, vocabulary

    def detect(self, segm: np.ndarray, objects: Iterable[int]) -> list[Detection]:
        found = self.inner.detect(segm, objects)
        if self.level == 0:
            return found
        out = []
        for det in found:
            swap, which = self.rng.random(2)
            texture, shape = self.vocabulary.name(det)
            if swap < self.level:
                if which < 0.5:
                    texture = self.vocabulary.other_texture(texture, self.rng)
                else:
                    shape = self.vocabulary.other_shape(shape, self.rng)
                det = Detection(det.obj_id, det.box, texture, shape)
            out.append(det)
        return out
