"""sweep_without_exceeding: push exactly the asked number of small blocks into a zone without crossing a line.

Task Description: "Sweep {det} {swept_obj} into {bounds} without exceeding {constraint}." det is a word; the swept
object, the three-sided rectangle (bounds) and the line (constraint) are object images.
Randomizations: 1-3 swept small blocks (p .5/.25/.25) scattered in one of two 0.18 m squares far from the robot,
as many distractor blocks of another texture in the other (0.09 m squares); the rectangle is fixed at
(0.41, 0) with its open side toward +x, the line across it at a random depth; det drawn from the words that fit
the count ("any", "one", ..., "all").
Success Conditions: exactly det's number of swept blocks lie wholly in the zone between the line and the
rectangle's open edge; failure if a swept block touches the line, a distractor enters the zone, or too many
blocks are in.
"""
from __future__ import annotations

import math

import numpy as np

from ..effectors import SPATULA, SPATULA_HALF_EXTENTS
from ..records import Action, PromptAsset, Status
from ..shapes import SHAPES
from ..world import X_BOUNDS, Y_BOUNDS
from .base import SceneError, Task, register_task

DET_COUNT = {"any": 1, "one": 1, "two": 2, "three": 3}
SWEPT_SCALE_IN_PROMPT = 4.0  # a 3 cm block is a few pixels wide; its prompt image shows it enlarged
BASE_XY = (0.41, 0.0)
RECTANGLE_SIZE = 0.2  # centre-line square of the three-sided rectangle at scale 1
BASE_SCALE = 1.35  # VIMA enlarges the 0.2 m rectangle and the line by this factor
LINE_DEPTH = (0.25, 0.6)  # where the line lies across the rectangle, as a fraction of its depth
BORN_CORNERS = ((0.57, -0.22), (0.58, 0.03))
FLAT = 0.002  # height of the flat rectangle and line (m)


@register_task
class SweepWithoutExceeding(Task):
    name = "sweep_without_exceeding"
    template = "Sweep {det} {swept_obj} into {bounds} without exceeding {constraint}."
    group = "visual constraint satisfaction"
    end_effector = SPATULA
    max_steps = 8

    def reset(self):
        p, rng = self.pools, self.rng
        count = int(rng.choice([1, 2, 3], p=[0.5, 0.25, 0.25]))
        swept_texture = self.choice(p.dragged_textures)
        distractor_texture = self.choice([t for t in p.dragged_textures if t != swept_texture])
        base_texture = self.choice(p.base_textures)
        line_texture = self.choice([t for t in p.base_textures if t != base_texture])
        rect_spec, line_spec = SHAPES["three-sided rectangle"], SHAPES["line"]
        # Our rectangle opens toward +y; turned by -90 degrees (as VIMA turns its own) it opens toward +x.
        base = self.world.add_object(
            "three-sided rectangle", base_texture, (*BASE_XY, FLAT / 2), yaw=-math.pi / 2,
            scale=(BASE_SCALE, BASE_SCALE, FLAT / rect_spec.size[2]), role="base")
        depth = RECTANGLE_SIZE * BASE_SCALE
        line_x = BASE_XY[0] + (rng.uniform(*LINE_DEPTH) - 0.5) * depth
        # VIMA's line is 0.25 x 0.04 m, lengthened by BASE_SCALE, lying across the rectangle (along y).
        long_axis = 1 if line_spec.size[1] >= line_spec.size[0] else 0
        length, width = 0.25 * BASE_SCALE, 0.04
        line_scale = [FLAT / line_spec.size[2]] * 3
        line_scale[long_axis] = length / line_spec.size[long_axis]
        line_scale[1 - long_axis] = width / line_spec.size[1 - long_axis]
        line = self.world.add_object("line", line_texture, (line_x, BASE_XY[1], FLAT / 2),
                                     yaw=0.0 if long_axis == 1 else math.pi / 2, scale=tuple(line_scale),
                                     role="constraint")
        lo, hi = self.world.bc.getAABB(line.obj_id)
        self.line_box = (lo[0], hi[0], lo[1], hi[1])
        self.zone = (hi[0], BASE_XY[0] + depth / 2, BASE_XY[1] - depth / 2, BASE_XY[1] + depth / 2)
        corners = [BORN_CORNERS[i] for i in rng.permutation(2)]
        swept = self._scatter(count, swept_texture, corners[0], 0.18, "dragged")
        self.distractors = self._scatter(count, distractor_texture, corners[1], 0.09, "distractor")
        dets = [d for d, k in DET_COUNT.items() if k <= count] + ["all"]
        det = self.choice(dets)
        self.swept = [o.obj_id for o in swept]
        self.target_count = DET_COUNT.get(det, count)
        self.info = {"det": det, "num_swept": count, "target_count": self.target_count}
        shown = swept[0]
        swept_asset = PromptAsset("swept_obj", "object",
                                  self.world.render_object_asset(shown, display_scale=SWEPT_SCALE_IN_PROMPT),
                                  [shown])
        prompt = self.template.replace("{det}", det)
        return prompt, [swept_asset, self.object_asset("bounds", base), self.object_asset("constraint", line)]

    def _scatter(self, count, texture, corner, spread, role):
        placed = []
        for _ in range(200):
            if len(placed) == count:
                break
            xy = np.array(corner) + self.rng.random(2) * spread
            if not (X_BOUNDS[0] + 0.02 < xy[0] < X_BOUNDS[1] - 0.02 and Y_BOUNDS[0] + 0.02 < xy[1] < Y_BOUNDS[1] - 0.02):
                continue  # VIMA rejects spots outside the workspace too
            if all(np.linalg.norm(xy - self.world.xy(o.obj_id)) > 0.045 for o in placed):
                placed.append(self.spawn("small block", texture, role, position=tuple(map(float, xy))))
        if len(placed) < count:
            raise SceneError("cannot scatter the small blocks")
        return placed

    # ---------------------------------------------------------------- checks
    def _corners(self, obj_id: int) -> np.ndarray:
        w = self.world
        half = np.asarray(w.info(obj_id).size[:2]) / 2
        yaw = w.pose(obj_id).yaw
        c, s = math.cos(yaw), math.sin(yaw)
        local = np.array([[sx * half[0], sy * half[1]] for sx in (-1, 1) for sy in (-1, 1)])
        return w.xy(obj_id) + local @ np.array([[c, s], [-s, c]])

    @staticmethod
    def _inside(points: np.ndarray, box) -> np.ndarray:
        x0, x1, y0, y1 = box
        return (points[:, 0] > x0) & (points[:, 0] < x1) & (points[:, 1] > y0) & (points[:, 1] < y1)

    def in_zone(self, obj_id: int) -> bool:
        return bool(self._inside(self._corners(obj_id), self.zone).all())

    def evaluate(self) -> Status:
        w = self.world
        for obj_id in self.swept:
            if self._inside(self._corners(obj_id), self.line_box).any():
                return Status(False, "a swept block touches the line")
            if not w.in_workspace(obj_id):
                return Status(False, "a swept block left the workspace")
        for obj in self.distractors:
            if self._inside(self._corners(obj.obj_id), self.zone).any():
                return Status(False, "a distractor block entered the zone")
        n_in = sum(self.in_zone(i) for i in self.swept)
        if n_in > self.target_count:
            return Status(False, f"{n_in} blocks in the zone, {self.target_count} asked")
        return Status(n_in == self.target_count)

    # ---------------------------------------------------------------- oracle
    def oracle(self) -> Action:
        """Push a block whose straight path into a free lane of the zone meets no other block."""
        w = self.world
        x0, x1, y0, y1 = self.zone
        target_x = (x0 + x1) / 2 + 0.015
        done = [i for i in self.swept if self.in_zone(i)]
        lanes_taken = [w.xy(i)[1] for i in done]
        best = None
        for obj_id in sorted((i for i in self.swept if i not in done), key=lambda i: -w.xy(i)[0]):
            start = w.xy(obj_id)
            for ty in self._lanes(start[1], y0, y1, lanes_taken):
                end = np.array([target_x, ty])
                blocked = self._blockers(obj_id, start, end)
                if best is None or blocked < best[0]:
                    best = (blocked, obj_id, start, end)
                if blocked == 0:
                    break
            if best[0] == 0:
                break
        _, obj_id, start, end = best
        return Action(tuple(map(float, start)), tuple(map(float, end)), obj_id=obj_id)

    @staticmethod
    def _lanes(y: float, y0: float, y1: float, taken: list[float]) -> list[float]:
        """Target y values in the zone, the block's own y (clipped) first, kept clear of blocks already in."""
        lo, hi = y0 + 0.03, y1 - 0.03
        base = float(np.clip(y, lo, hi))
        options = [base] + [float(np.clip(base + d, lo, hi)) for d in (0.05, -0.05, 0.1, -0.1)]
        return [o for o in options if all(abs(o - t) > 0.045 for t in taken)] or [base]

    def _blockers(self, obj_id: int, start: np.ndarray, end: np.ndarray) -> int:
        """Other movable objects in the corridor swept by the blade and the pushed block."""
        w = self.world
        d = end - start
        length = float(np.linalg.norm(d))
        u = d / max(length, 1e-9)
        n = np.array([-u[1], u[0]])
        half_width = max(SPATULA_HALF_EXTENTS[1], 0.025) + 0.03
        count = 0
        for other in w.bodies:
            if other == obj_id or not w.is_movable(other):
                continue
            rel = w.xy(other) - start
            along, across = rel @ u, rel @ n
            if -0.06 < along < length + 0.04 and abs(across) < half_width:
                count += 1
        return count
