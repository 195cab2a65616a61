"""visual_manipulation: put the object shown into the base shown.

Task Description: "Put the {dragged_obj_1} into the {base_obj}." Both placeholders are object images.
Randomizations: base shape and texture from the partition's base pools; the dragged object and one distractor from
the dragged pools (the distractor differs in shape or texture); free positions, random yaws.
Success Conditions: the dragged object within 0.10 m of the base centre; the distractor not on the base.
"""
from __future__ import annotations

from vimagen.sim.tasks.base import PlaceGoal, Task, register_task


@register_task
class VisualManipulation(Task):
    name = "visual_manipulation"
    template = "Put the {dragged_obj_1} into the {base_obj}."
    group = "simple object manipulation"
    max_steps = 3
    tolerance = 0.10

    def reset(self):
        p = self.pools
        base = self.spawn(self.choice(p.base_shapes), self.choice(p.base_textures), "base")
        shape, texture = self.choice(p.dragged_shapes), self.choice(p.dragged_textures)
        dragged = self.spawn(shape, texture, "dragged")
        other = self.distinct_look(shape, texture)
        self.spawn(*other, "distractor")
        self.stages = [[PlaceGoal(dragged.obj_id, (0.0, 0.0), self.tolerance, target_obj=base.obj_id)]]
        return self.template, [self.object_asset("dragged_obj_1", dragged), self.object_asset("base_obj", base)]
