"""Detection text: which objects an image shows and where, in LLaRA's words."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from detectors import Detection, Detector

from .episodes import ObjectName
from .geometry import box_numbers, box_text


@dataclass(frozen=True)
class Located:
    """An object and its LLaRA box numbers (cx, cy, w, h), normalised."""

    obj: ObjectName
    box: tuple[float, float, float, float]

    @property
    def text(self) -> str:
        """ "<p>{texture} {shape}</p> at <b>(cx, cy), {w, h}</b>" (no final dot)."""
        return f"{self.obj.text} at {box_text(self.box)}"


def locate(detector: Detector, segm: np.ndarray, objects: list[ObjectName]) -> list[Located]:
    """The objects the detector finds in the view, in the order given; objects not seen are left out."""
    by_id = {o.obj_id: o for o in objects}
    height, width = segm.shape
    return [
        Located(_name(d, by_id), box_numbers(d.box, width, height))
        for d in detector.detect(segm, [o.obj_id for o in objects])
    ]


def _name(d: Detection, by_id: dict[int, ObjectName]) -> ObjectName:
    """The object as the detector names it: its own name unless the detector read other words (label noise) or
    found an object that is not there (spurious)."""
    own = by_id.get(d.obj_id)
    if own is not None and d.texture is None and d.shape is None:
        return own
    return ObjectName(d.obj_id, d.shape or own.shape, d.texture or own.texture)


def scene_text(located: list[Located]) -> str:
    """LLaRA's scene description: "<scene>" + one "... at <b>...</b>." line per object + "</scene>"."""
    return "<scene>" + "\n".join(f"{item.text}." for item in located) + "</scene>"


@dataclass(frozen=True)
class Detections:
    """The boxes behind a request's text, as the detector (and its noise) gave them.

    `prompt`: per prompt asset (by name), its objects in the asset's own front view. `observations`: per
    observation index t (0 .. the current step), the episode's objects in that front view; given for every
    observation so far, also where the format's text does not describe it (d-inbc describes prompt assets only).
    """

    prompt: Mapping[str, tuple[Located, ...]]
    observations: Mapping[int, tuple[Located, ...]]
