"""rearrange: move the objects to the poses a scene picture shows.

Task Description: "Rearrange to this {scene}." The scene is a picture of the table with the dragged objects at
their target poses (no distractor).
Randomizations: 1, 2 or 3 dragged objects (p .4/.4/.2), shapes and textures drawn independently from the
dragged pools (all 49 textures at L3); targets at free poses with random yaws; each object starts at a free pose
clear of every target. With one object there is a distractor of another shape (texture from all 49), half the
time sitting on the target, so that it has to be moved away first.
Success Conditions: every dragged object within 0.10 m (xy) of its target, in any order; then no distractor
within 0.10 m of a target and no dragged object within 0.10 m of the distractor.
"""
from __future__ import annotations

from vimagen.sim.partitions import ALL_TEXTURES
from vimagen.sim.tasks._scenes import GoalTask, rearrangement
from vimagen.sim.tasks.base import PlaceGoal, register_task


@register_task
class Rearrange(GoalTask):
    name = "rearrange"
    template = "Rearrange to this {scene}."
    group = "visual goal reaching"
    max_steps = 5
    tolerance = 0.10
    default_dragged_textures = ALL_TEXTURES  # VIMA's default at L3 (the other levels pass a texture set)

    def reset(self):
        r = self.arrangement = rearrangement(self)
        self.stages = [[PlaceGoal(d.obj_id, t[:2], self.tolerance) for d, t in zip(r.dragged, r.targets)]]
        self.oracle_yaw = {(0, d.obj_id): t[2] for d, t in zip(r.dragged, r.targets)}
        if r.away is not None:
            self.oracle_only[0] = [PlaceGoal(r.distractor.obj_id, r.away[:2], self.tolerance)]
            self.oracle_yaw[(0, r.distractor.obj_id)] = r.away[2]
        self.info = {"num_dragged": len(r.dragged), "conflict": r.away is not None,
                     "targets": [list(t) for t in r.targets]}
        return self.template, [r.scene]

    def final_failure(self):
        r = self.arrangement
        if r.distractor is None:
            return None
        return self.distractor_failure([r.distractor.obj_id], [t[:2] for t in r.targets],
                                       [d.obj_id for d in r.dragged], self.tolerance)
