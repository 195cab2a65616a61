"""pick_in_order_then_restore: carry an object through two bases in order, then back into its own.

Task Description: "Put {dragged_obj} into {base_obj_1} then {base_obj_2}. Finally restore it into its
original container." The object and the two bases are object images.
Randomizations: six bases of one shape and size (from the base pool; no pan, as in VIMA's L3) with six
distinct base textures on a 2 x 3 grid (x = 0.375, 0.625; y = -0.25, 0, 0.25), yaw 0; a random permutation of
the cells gives the object's own base, target bases 1 and 2 and three empty ones; the dragged object (dragged
pools) rests in its own base, yaw 0.
Success Conditions: the object within 0.05 m (xy) of base 1, then base 2, then its original base. Failure if
it reaches a later base before the current one (its original base counts only once it has left it), or leaves
the workspace.
"""
from __future__ import annotations

import numpy as np

from vimagen.sim.shapes import SHAPES
from vimagen.sim.tasks.base import PlaceGoal, Task, register_task

CELLS = tuple((x, y) for x in (0.375, 0.625) for y in (-0.25, 0.0, 0.25))
NO_GRID_BASES = ("pan",)  # its handle reaches into the next cell; VIMA's L3 gives this task pallets only


@register_task
class PickInOrderThenRestore(Task):
    name = "pick_in_order_then_restore"
    template = ("Put {dragged_obj} into {base_obj_1} then {base_obj_2}. Finally restore it into its original "
                "container.")
    group = "visual reasoning"
    max_steps = 4
    tolerance = 0.05

    def reset(self):
        p = self.pools
        base_shapes = [s for s in p.base_shapes if s not in NO_GRID_BASES]
        if not base_shapes:
            raise ValueError(f"partition {p.partition} gives {self.name} no base shape that fits its grid "
                             f"({', '.join(p.base_shapes)} only)")
        base_shape = self.choice(base_shapes)
        textures = self.choice(p.base_textures, size=len(CELLS))
        order = [int(k) for k in self.rng.permutation(len(CELLS))]
        bases = [self.spawn(base_shape, t, "base", position=CELLS[k], yaw=0.0)
                 for k, t in zip(order, textures)]
        home, first, second = bases[:3]
        dragged = self._spawn_in(home)
        route = zip((order[1], order[2], order[0]), (first, second, home))
        self.stages = [[PlaceGoal(dragged.obj_id, CELLS[k], self.tolerance, target_obj=b.obj_id)]
                       for k, b in route]
        self.info = {"cells": order[:3]}  # own base, base 1, base 2
        assets = [self.object_asset("dragged_obj", dragged), self.object_asset("base_obj_1", first),
                  self.object_asset("base_obj_2", second)]
        return self.template, assets

    def _spawn_in(self, base):
        """The dragged object just above what its base holds up at its centre; it settles in later."""
        p, w = self.pools, self.world
        shape, texture = self.choice(p.dragged_shapes), self.choice(p.dragged_textures)
        size = SHAPES[shape].size
        xy = w.xy(base.obj_id)
        offsets = np.stack(np.meshgrid(*(np.linspace(-s / 2, s / 2, 5) for s in size[:2])), -1)
        offsets = offsets.reshape(-1, 2)
        z = w.surface_height(xy + offsets) + size[2] / 2 + 0.002
        return self.spawn(shape, texture, "dragged", position=(float(xy[0]), float(xy[1]), z), yaw=0.0)

    def failure(self):
        reason = super().failure()
        if reason is not None:
            return reason
        for k in range(self.stage + 1, len(self.stages)):
            if k == len(self.stages) - 1 and self.stage == 0:
                continue  # still sitting in its own base
            if self.goal_reached(self.stages[k][0]):
                return "the object went into a base out of order"
        return None
