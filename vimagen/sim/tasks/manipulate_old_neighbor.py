"""manipulate_old_neighbor: put an object into a base, then the object that used to be next to it.

Task Description: "First put {dragged_obj} into {base_obj} then put the object that was previously at its
{direction} into the same {base_obj}." The object and the base are object images; the direction is a word.
Randomizations: a grid of 3 rows (x = 0.375, 0.5, 0.625) by 2 columns (y = -0.25, 0) with one empty cell:
the target's cell, then a direction (north = -x, south = +x, west = -y, east = +y) redrawn until its
neighbour cell exists, then the empty cell among the four others; the five objects' (shape, texture) drawn
without replacement from the dragged pools, yaw 0; the base from the base pools at (0.5, 0.25), yaw 0.
Success Conditions: the target, then its old neighbour, each within 0.10 m (xy) of the base centre. Failure if
the neighbour reaches the base first, a distractor lands on the base, a goal object is put onto a distractor,
or a goal object leaves the workspace.
"""
from __future__ import annotations

import numpy as np

from vimagen.sim.tasks.base import PlaceGoal, Task, register_task

ROWS_X = (0.375, 0.5, 0.625)
COLUMNS_Y = (-0.25, 0.0)
BASE_XY = (0.5, 0.25)
DIRECTIONS = {"north": (-1, 0), "south": (1, 0), "west": (0, -1), "east": (0, 1)}  # (row, column) steps


@register_task
class ManipulateOldNeighbor(Task):
    name = "manipulate_old_neighbor"
    template = ("First put {dragged_obj} into {base_obj} then put the object that was previously at its "
                "{direction} into the same {base_obj}.")
    group = "visual reasoning"
    max_steps = 4
    tolerance = 0.10

    def reset(self):
        p, rng = self.pools, self.rng
        cells = [(r, c) for r in range(len(ROWS_X)) for c in range(len(COLUMNS_Y))]
        target = cells[int(rng.integers(len(cells)))]
        while True:
            direction = self.choice(DIRECTIONS)
            dr, dc = DIRECTIONS[direction]
            neighbour = (target[0] + dr, target[1] + dc)
            if neighbour in cells:
                break
        others = [c for c in cells if c not in (target, neighbour)]
        empty = others[int(rng.integers(len(others)))]
        occupied = [c for c in cells if c != empty]  # row-major order, as VIMA adds them
        n_textures = len(p.dragged_textures)
        looks = rng.choice(len(p.dragged_shapes) * n_textures, len(occupied), replace=False)
        placed = {}
        for cell, look in zip(occupied, looks):
            i, j = divmod(int(look), n_textures)
            shape, texture = p.dragged_shapes[i], p.dragged_textures[j]
            role = "dragged" if cell in (target, neighbour) else "distractor"
            placed[cell] = self._spawn_centred(shape, texture, role, (ROWS_X[cell[0]], COLUMNS_Y[cell[1]]))
        base_look = self.choice(p.base_shapes), self.choice(p.base_textures)
        base = self.spawn(*base_look, "base", position=BASE_XY, yaw=0.0)
        first, second = placed[target], placed[neighbour]
        self.stages = [[PlaceGoal(o.obj_id, BASE_XY, self.tolerance, target_obj=base.obj_id)]
                       for o in (first, second)]
        self.info = {"direction": direction, "target_cell": list(target), "empty_cell": list(empty)}
        self._moved = -1  # the object the last action moved
        prompt = self.template.replace("{direction}", direction)
        return prompt, [self.object_asset("dragged_obj", first), self.object_asset("base_obj", base)]

    def _spawn_centred(self, shape: str, texture: str, role: str, cell: tuple[float, float]):
        """An object at yaw 0 whose bounding box (not its centroid) is centred on the cell, so that shapes
        with an off-centre centroid (letter T, triangle, L-block) never reach into the next cell."""
        w = self.world
        info = self.spawn(shape, texture, role, position=cell, yaw=0.0)
        lo, hi = w.bc.getAABB(info.obj_id)  # PyBullet's margin is the same on all sides: the centre is exact
        shift = np.asarray(cell) - (np.asarray(lo[:2]) + hi[:2]) / 2
        w.set_pose(info.obj_id, tuple(np.asarray(cell) + shift), yaw=0.0)
        info.pose_before = w.pose(info.obj_id)
        return info

    def after_action(self, action, moved):
        self._moved = moved

    def failure(self):
        reason = super().failure()
        if reason is not None:
            return reason
        if self.stage == 0 and self.goal_reached(self.stages[1][0]):
            return "the old neighbour was put into the base first"
        w, moved = self.world, self._moved
        if moved in (g.obj_id for stage in self.stages[self.stage:] for g in stage):
            for info in w.objects:
                near = np.linalg.norm(w.xy(info.obj_id) - w.xy(moved)) <= self.tolerance
                if info.role == "distractor" and near:
                    return f"{w.info(moved).description} was put onto the distractor {info.description}"
        return None
