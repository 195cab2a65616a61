"""Oracle detections: the tight box of each object's pixels in the segmentation mask."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from .base import Detection


class ExactDetector:
    """Boxes read from the segmentation mask (min/max row and column of the object's id)."""

    def detect(self, segm: np.ndarray, objects: Iterable[int]) -> list[Detection]:
        if segm.ndim != 2:
            raise ValueError(f"segmentation must be a 2-D id image (got shape {segm.shape})")
        found = []
        for obj_id in objects:
            mask = segm == obj_id
            cols = np.flatnonzero(mask.any(axis=0))
            if cols.size == 0:
                continue
            rows = np.flatnonzero(mask.any(axis=1))
            found.append(Detection(int(obj_id), (int(cols[0]), int(rows[0]), int(cols[-1]), int(rows[-1]))))
        return found
