"""Location noise: another detector's boxes, shifted at random (LiteVLP's location-noise test)."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from .base import Detection, Detector


class NoisyDetector:
    """`loc` noise. Wraps `inner`; every box moves by (dx, dy) with dx ~ Normal(0, level * w) and
    dy ~ Normal(0, level * h), where w = x2 - x1 and h = y2 - y1 are the box's own width and height in pixels
    (at least 1), rounded to whole pixels and limited so the box stays inside the image. Boxes keep their size.
    So level 0.5 moves a box's centre by half its size (one standard deviation) along each axis. Draws come from
    `rng` only, so a generator seeded per image gives the same boxes on every run.

    Args:
        inner: the detector whose boxes are perturbed.
        level: noise level (LiteVLP reports 0.2, 0.5 and 0.8); 0 returns `inner`'s boxes unchanged.
        rng: the generator that every draw comes from.
    """

    kind = "loc"

    def __init__(self, inner: Detector, level: float, rng: np.random.Generator):
        if level < 0:
            raise ValueError(f"noise level must be >= 0 (got {level})")
        self.inner = inner
        self.level = float(level)
        self.rng = rng

    def detect(self, segm: np.ndarray, objects: Iterable[int]) -> list[Detection]:
        found = self.inner.detect(segm, objects)
        if self.level == 0:
            return found
        height, width = segm.shape
        noisy = []
        for det in found:
            x1, y1, x2, y2 = det.box
            w, h = x2 - x1, y2 - y1
            dx, dy = self.rng.normal(0.0, self.level, size=2) * (max(w, 1), max(h, 1))
            dx = int(np.clip(round(dx), -x1, width - 1 - x2))
            dy = int(np.clip(round(dy), -y1, height - 1 - y2))
            noisy.append(Detection(det.obj_id, (x1 + dx, y1 + dy, x2 + dx, y2 + dy), det.texture, det.shape))
        return noisy


LocationNoise = NoisyDetector
