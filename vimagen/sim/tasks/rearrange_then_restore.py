"""rearrange_then_restore: move the objects to the poses a scene picture shows, then put them back.

Task Description: "Rearrange objects to this setup {scene} and then restore." The scene is a picture of the
table with the dragged objects at their target poses (no distractor).
Randomizations: as rearrange: 1-3 dragged objects (p .4/.4/.2) from the dragged pools (all 49 textures at L3),
targets at free poses, starts clear of every target; with one object a distractor (texture from all 49), half
the time on the target. The restore goals come in a random order.
Success Conditions: first every dragged object within 0.10 m (xy) of its target (any order); only after that,
every dragged object back within 0.10 m of its start (any order); then no distractor within 0.10 m of a target
or a start, and no dragged object within 0.10 m of the distractor.
"""
from __future__ import annotations

from vimagen.sim.partitions import ALL_TEXTURES
from vimagen.sim.tasks._scenes import GoalTask, rearrangement
from vimagen.sim.tasks.base import PlaceGoal, register_task


@register_task
class RearrangeThenRestore(GoalTask):
    name = "rearrange_then_restore"
    template = "Rearrange objects to this setup {scene} and then restore."
    group = "visual goal reaching"
    max_steps = 8
    tolerance = 0.10
    default_dragged_textures = ALL_TEXTURES  # VIMA's default at L3 (the other levels pass a texture set)

    def reset(self):
        r = self.arrangement = rearrangement(self)
        tol = self.tolerance
        order = [int(i) for i in self.rng.permutation(len(r.dragged))]
        self.stages = [[PlaceGoal(d.obj_id, t[:2], tol) for d, t in zip(r.dragged, r.targets)],
                       [PlaceGoal(r.dragged[i].obj_id, r.starts[i][:2], tol) for i in order]]
        for d, t, s in zip(r.dragged, r.targets, r.starts):
            self.oracle_yaw[(0, d.obj_id)] = t[2]
            self.oracle_yaw[(1, d.obj_id)] = s[2]
        if r.away is not None:
            self.oracle_only[0] = [PlaceGoal(r.distractor.obj_id, r.away[:2], tol)]
            self.oracle_yaw[(0, r.distractor.obj_id)] = r.away[2]
        self.info = {"num_dragged": len(r.dragged), "conflict": r.away is not None,
                     "targets": [list(t) for t in r.targets], "restore_order": order}
        return self.template, [r.scene]

    def final_failure(self):
        r = self.arrangement
        if r.distractor is None:
            return None
        return self.distractor_failure([r.distractor.obj_id], [t[:2] for t in r.targets + r.starts],
                                       [d.obj_id for d in r.dragged], self.tolerance)
