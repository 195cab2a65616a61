"""sweep_without_touching (L4): push small blocks into a zone past a line that they must never touch.

Task Description: "Sweep {det} {swept_obj} into {bounds} without touching {constraint}." det is a word; the
swept object, the three-sided rectangle (bounds) and the line (constraint) are object images.
Randomizations: 1-3 swept small blocks (p .5/.25/.25) scattered in one of two 0.18 m squares far from the
robot, as many distractor blocks of another texture in the other; the rectangle (0.172 m deep, 0.30 m wide) is
fixed at (0.39, 0) with its open side toward +x, and the line (0.1875 m long) lies just outside that opening,
blocking its middle; det drawn from the words that fit the count ("any", "one", ..., "all").
Success Conditions: exactly det's number of swept blocks lie wholly inside the rectangle. Failure if a swept
block touches the line at any time (also on its way during a push), a distractor block enters the zone, too
many blocks are in, or a swept block leaves the workspace.
"""
from __future__ import annotations

import math

import numpy as np

from ..records import Action, PromptAsset, Status
from ..shapes import SHAPES
from .base import register_task
from .sweep_without_exceeding import (
    BORN_CORNERS,
    DET_COUNT,
    FLAT,
    SWEPT_SCALE_IN_PROMPT,
    SweepWithoutExceeding,
)

BASE_XY = (0.39, 0.0)
ZONE_DEPTH, ZONE_WIDTH = 0.2 * 0.86, 0.2 * 1.5  # VIMA's rectangle, x by y (centre line of its bands)
LINE_LENGTH, LINE_WIDTH = 0.25 * 0.75, 0.04  # "easy" difficulty shortens the line to 3/4
LINE_X = BASE_XY[0] + ZONE_DEPTH / 2 + LINE_WIDTH / 2  # just outside the opening
SPREAD = 0.18  # both piles scatter over 0.18 m squares
PATH_STEP = 0.005  # spacing (m) of the positions checked along a block's path during a push
# The oracle's route: a block in front of the line goes out to a side lane, down the lane past the line, then
# sideways into the zone, to one of a few slots that keep later blocks' paths clear of earlier ones.
LANE_Y = 0.19375
INSIDE_Y = 0.14375  # |y| below this is in front of the line (blocked)
PAST_X = 0.456  # x below this is past the line, level with the zone
LANE_START_X = 0.623
SLOT_X = (0.36, 0.43)
SLOT_DEPTH = (0.0, 0.06, 0.11)  # |y| of the slots, deepest first


@register_task
class SweepWithoutTouching(SweepWithoutExceeding):
    name = "sweep_without_touching"
    template = "Sweep {det} {swept_obj} into {bounds} without touching {constraint}."
    max_steps = 14

    def reset(self):
        p, rng, w = self.pools, self.rng, self.world
        count = int(rng.choice([1, 2, 3], p=[0.5, 0.25, 0.25]))
        swept_texture = self.choice(p.dragged_textures)
        distractor_texture = self.choice([t for t in p.dragged_textures if t != swept_texture])
        base_texture = self.choice(p.base_textures)
        line_texture = self.choice([t for t in p.base_textures if t != base_texture])
        rect_spec, line_spec = SHAPES["three-sided rectangle"], SHAPES["line"]
        # Our rectangle opens toward +y; turned by -90 degrees its local x runs along world y, opening to +x.
        rect_scale = (ZONE_WIDTH / 0.2, ZONE_DEPTH / 0.2, FLAT / rect_spec.size[2])
        base = w.add_object("three-sided rectangle", base_texture, (*BASE_XY, FLAT / 2), yaw=-math.pi / 2,
                            scale=rect_scale, role="base")
        long_axis = 1 if line_spec.size[1] >= line_spec.size[0] else 0
        line_scale = [FLAT / line_spec.size[2]] * 3
        line_scale[long_axis] = LINE_LENGTH / line_spec.size[long_axis]
        line_scale[1 - long_axis] = LINE_WIDTH / line_spec.size[1 - long_axis]
        line = w.add_object("line", line_texture, (LINE_X, BASE_XY[1], FLAT / 2), scale=tuple(line_scale),
                            yaw=0.0 if long_axis == 1 else math.pi / 2, role="constraint")
        for marking in (base, line):  # floor markings, as in VIMA: blocks and the spatula pass over them
            w.bc.setCollisionFilterGroupMask(marking.obj_id, -1, 0, 0)
        self.line_box = (LINE_X - LINE_WIDTH / 2, LINE_X + LINE_WIDTH / 2, -LINE_LENGTH / 2, LINE_LENGTH / 2)
        self.zone = (BASE_XY[0] - ZONE_DEPTH / 2, BASE_XY[0] + ZONE_DEPTH / 2, -ZONE_WIDTH / 2,
                     ZONE_WIDTH / 2)
        corners = [BORN_CORNERS[i] for i in rng.permutation(2)]
        swept = self._scatter(count, swept_texture, corners[0], SPREAD, "dragged")
        self.distractors = self._scatter(count, distractor_texture, corners[1], SPREAD, "distractor")
        det = self.choice([d for d, k in DET_COUNT.items() if k <= count] + ["all"])
        self.swept = [o.obj_id for o in swept]
        self.target_count = DET_COUNT.get(det, count)
        self.info = {"det": det, "num_swept": count, "target_count": self.target_count}
        self._touched = False
        self._rest = {}
        swept_image = w.render_object_asset(swept[0], display_scale=SWEPT_SCALE_IN_PROMPT)
        swept_asset = PromptAsset("swept_obj", "object", swept_image, [swept[0]])
        prompt = self.template.replace("{det}", det)
        return prompt, [swept_asset, self.object_asset("bounds", base), self.object_asset("constraint", line)]

    # ---------------------------------------------------------------- checks
    def after_action(self, action, moved):
        """Did a swept block touch the line on its way? Its corners are followed along a straight path from
        where it rested before the push to where it rests now (VIMA checks during the motion)."""
        for obj_id, before in self._rest.items():
            after = self._corners(obj_id)
            travel = float(np.abs(after - before).max())
            for t in np.linspace(0.0, 1.0, max(2, math.ceil(travel / PATH_STEP) + 1)):
                if self._inside((1 - t) * before + t * after, self.line_box).any():
                    self._touched = True
                    return

    def evaluate(self) -> Status:
        w = self.world
        self._rest = {i: self._corners(i) for i in self.swept}
        for obj_id in self.swept:
            if self._touched or self._inside(self._rest[obj_id], self.line_box).any():
                return Status(False, "a swept block touched the line")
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
        """Next push of the block furthest along its route (out to the lane, down it, into the zone) whose
        path meets the fewest other blocks."""
        w = self.world
        inside = [i for i in self.swept if self.in_zone(i)]
        best = None
        for obj_id in (i for i in self.swept if i not in inside):
            start = w.xy(obj_id)
            phase, end = self._next_push(obj_id, start, len(inside))
            key = (-phase, self._blockers(obj_id, start, end))
            if best is None or key < best[0]:
                best = (key, obj_id, start, end)
        _, obj_id, start, end = best
        return Action(tuple(map(float, start)), tuple(map(float, end)), obj_id=obj_id)

    def _next_push(self, obj_id: int, xy: np.ndarray, n_inside: int) -> tuple[int, np.ndarray]:
        """(route phase 1-3, end of the push) for a block at `xy` while `n_inside` blocks are in the zone."""
        side = 1.0 if xy[1] >= 0 else -1.0
        if abs(xy[1]) < INSIDE_Y and xy[0] > PAST_X:
            return 1, np.array([LANE_START_X, side * LANE_Y])
        if xy[0] > PAST_X:
            return 2, np.array([SLOT_X[n_inside % len(SLOT_X)], side * LANE_Y])
        x = float(np.clip(xy[0], SLOT_X[0] - 0.02, SLOT_X[-1]))
        for depth in SLOT_DEPTH:
            end = np.array([x, side * depth])
            if self._blockers(obj_id, xy, end) == 0:
                return 3, end
        return 3, np.array([x, side * SLOT_DEPTH[-1]])
