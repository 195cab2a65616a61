"""The detector interface and its record."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Protocol

import numpy as np


@dataclass(frozen=True)
class Detection:
    """One object found in an image. `box` is (x1, y1, x2, y2) in pixels, inclusive: x1/x2 the first and last
    column, y1/y2 the first and last row that show the object (origin top-left).

    `texture` / `shape` are the words the detector read where they differ from the object's own (label noise);
    a spurious box (no such object) has a negative `obj_id` and both words set.
    """

    obj_id: int
    box: tuple[int, int, int, int]
    texture: str | None = None
    shape: str | None = None


class Detector(Protocol):
    def detect(self, segm: np.ndarray, objects: Iterable[int]) -> list[Detection]:
        """Boxes of the objects `objects` (ids) in the view whose segmentation is `segm` (uint8 HxW).

        Objects not found are left out; the result keeps the order of `objects`.
        """
        ...
