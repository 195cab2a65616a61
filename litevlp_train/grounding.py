"""Grounding supervision for image tokens: an auxiliary loss that names, for every LLM image token of an
observation, the texture and the shape of the object whose box centre lies in the token's cell (or background).

Why: trained from scratch, the ViT and the LLM must discover together that a coordinate in the answer belongs to
one image token, which a small model on CPU does not do within an hour (the learning-loop notes). The converted data
already says where every object of every observation frame is: aux-b's obj_det answers list each object's name and
box. `BoxIndex` reads them once; `token_targets` turns one frame's boxes into one class per image token of a
single-tile image (InternVL's pixel shuffle leaves the tokens in row-major order of a grid x grid layout over the
whole, squashed, frame); the model's `grounding_head` (a linear layer on the projected image features, what the LLM
sees) is trained with cross-entropy next to the language-model loss (`--grounding_weight`). The target is factorised,
texture and shape apart: full names (texture x shape, about 700 in aux-b of four tasks) are mostly rare, while each
texture and each shape is seen in many combinations.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

from converters.geometry import BOX

from .constants import CURRENT_OBSERVATION_ROLES, IGNORE_INDEX

BACKGROUND = 0
NAMED_BOX = re.compile(r"<p>(.*?)</p> at " + BOX.pattern)  # a D-inBC description: the name, then its box


@dataclass(frozen=True)
class Box:
    name: str
    cx: float
    cy: float
    w: float
    h: float


def split_name(name: str) -> tuple[str, str]:
    """(texture, shape) of an object name: the shape is the longest of the simulator's shape names the name ends
    with ("yellow paisley L-shaped block" -> ("yellow paisley", "L-shaped block")); a name ending in none is all
    shape."""
    from vimagen.sim.shapes import SHAPES

    shape = max((s for s in SHAPES if name == s or name.endswith(" " + s)), key=len, default=name)
    return name[: len(name) - len(shape)].strip(), shape


@dataclass
class BoxIndex:
    """Every described observation frame's boxes, keyed by (episode, frame), and the textures and shapes as
    classes (1 .. N each; 0 is background)."""

    frames: dict[tuple[str, int], list[Box]] = field(default_factory=dict)
    textures: list[str] = field(default_factory=list)
    shapes: list[str] = field(default_factory=list)

    @classmethod
    def from_rows(cls, rows) -> BoxIndex:
        """From a `datasets.Dataset` (or any iterable of dicts) holding obj_det rows; other rows are skipped."""
        index = cls()
        columns = ("set", "episode", "step", "conversations")
        view = rows.select_columns(list(columns)).filter(lambda s: s == "obj_det", input_columns="set") \
            if hasattr(rows, "select_columns") else rows
        for row in view:
            if row["set"] != "obj_det" or row["step"] is None or row["step"] < 0:
                continue  # prompt-asset frames: their boxes are not an observation's
            answer = next(t["value"] for t in row["conversations"] if t["from"] == "gpt")
            boxes = [Box(m[0], *map(float, m[1:])) for m in NAMED_BOX.findall(answer)]
            index.frames[(row["episode"], int(row["step"]))] = boxes
        parts = [split_name(b.name) for boxes in index.frames.values() for b in boxes]
        index.textures = sorted({t for t, _ in parts})
        index.shapes = sorted({s for _, s in parts})
        return index

    def __bool__(self) -> bool:
        return bool(self.frames)

    def classes(self, boxes: Iterable[Box]) -> list[tuple[Box, tuple[int, int]]]:
        """Each box with its (texture class, shape class); classes unknown to the index are background (0)."""
        textures = {t: i + 1 for i, t in enumerate(self.textures)}
        shapes = {s: i + 1 for i, s in enumerate(self.shapes)}
        out = []
        for b in boxes:
            texture, shape = split_name(b.name)
            out.append((b, (textures.get(texture, BACKGROUND), shapes.get(shape, BACKGROUND))))
        return out

    def targets(self, episode: str, frame: int, grid: int) -> list[tuple[int, int]] | None:
        """The frame's token classes, or None when the frame is not described."""
        boxes = self.frames.get((episode, int(frame)))
        return None if boxes is None else token_targets(self.classes(boxes), grid)


def token_targets(boxes: Sequence[tuple[Box, tuple[int, int]]], grid: int) -> list[tuple[int, int]]:
    """One (texture, shape) class pair per token of a grid x grid layout (row-major): the object whose box centre
    falls in the token's cell; where two do, the smaller box (an object lying on a base is the one picked there);
    elsewhere background (0, 0)."""
    out = [(BACKGROUND, BACKGROUND)] * (grid * grid)
    area = [float("inf")] * (grid * grid)
    for box, cls in boxes:
        row = min(max(int(box.cy * grid), 0), grid - 1)
        col = min(max(int(box.cx * grid), 0), grid - 1)
        k = row * grid + col
        if box.w * box.h < area[k]:
            out[k], area[k] = tuple(cls), box.w * box.h
    return out


def sample_targets(index: BoxIndex | None, episode: str, step: int, roles: Sequence[str],
                   tile_counts: Sequence[int], tokens_per_tile: int) -> list[tuple[int, int]] | None:
    """Targets for every image token of one sample (images in prompt order): the first single-tile observation gets
    its frame's classes, every other token is ignored. None when nothing in the sample is described."""
    if index is None or step is None or step < 0:
        return None
    grid = int(round(tokens_per_tile ** 0.5))
    out: list[tuple[int, int]] = []
    done = False
    for role, tiles in zip(roles, tile_counts):
        classes = None
        if not done and role in CURRENT_OBSERVATION_ROLES and tiles == 1:
            classes = index.targets(episode, step, grid)
            done = classes is not None
        out += classes if classes is not None else [(IGNORE_INDEX, IGNORE_INDEX)] * (tiles * tokens_per_tile)
    return out if done else None
