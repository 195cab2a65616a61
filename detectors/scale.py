"""Scale noise: another detector's boxes, their width and height jittered about the same centre."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from .base import Detection, Detector


class ScaleNoise:
    """`scale` noise. Every box's width and height are multiplied by independent factors 1 + Normal(0, level)
    (at least 0, so a box shrinks to one pixel at worst), about the box's centre, then clipped to the image.

    Args:
        inner: the detector whose boxes are perturbed.
        level: standard deviation of the relative size change (0.2: about 20 %).
        rng: the generator that every draw comes from.
    """

    kind = "scale"

    def __init__(self, inner: Detector, level: float, rng: np.random.Generator):
        if level < 0:
            raise ValueError(f"noise level must be >= 0 (got {level})")
        self.inner, self.level, self.rng = inner, float(level), rng

    def detect(self, segm: np.ndarray, objects: Iterable[int]) -> list[Detection]:
        found = self.inner.detect(segm, objects)
        if self.level == 0:
            return found
        height, width = segm.shape
        out = []
        for det in found:
            x1, y1, x2, y2 = det.box
            fw, fh = np.maximum(1.0 + self.rng.normal(0.0, self.level, size=2), 0.0)
            cx, cy, hw, hh = (x1 + x2) / 2, (y1 + y2) / 2, (x2 - x1) * fw / 2, (y2 - y1) * fh / 2
            box = (int(max(0, round(cx - hw))), int(max(0, round(cy - hh))),
                   int(min(width - 1, round(cx + hw))), int(min(height - 1, round(cy + hh))))
            out.append(Detection(det.obj_id, box, det.texture, det.shape))
        return out
