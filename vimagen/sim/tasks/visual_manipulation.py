"""visual_manipulation: put the object shown into the base shown.

Task Description: "Put the {dragged_obj_1} into the {base_obj}." Both placeholders are object images.
Randomizations: base shape and texture from the partition's base pools, the dragged object from the dragged pools;
one distractor drawn as VIMA does, uniformly from every (shape, texture) of the dragged and base pools together
except the dragged object's and the base's looks, so it is a base-type shape in about a fifth of the scenes (fixed,
like every base); free positions, random yaws. The oracle turns the object to the base's yaw, as VIMA's.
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
    turn_to_base = True

    def reset(self):
        p = self.pools
        base_look = (self.choice(p.base_shapes), self.choice(p.base_textures))
        base = self.spawn(*base_look, "base")
        shape, texture = self.choice(p.dragged_shapes), self.choice(p.dragged_textures)
        dragged = self.spawn(shape, texture, "dragged")
        looks = [(s, t) for s in p.dragged_shapes + p.base_shapes for t in p.dragged_textures + p.base_textures
                 if (s, t) not in ((shape, texture), base_look)]
        self.spawn(*self.choice(looks), "distractor")
        self.stages = [[PlaceGoal(dragged.obj_id, (0.0, 0.0), self.tolerance, target_obj=base.obj_id)]]
        return self.template, [self.object_asset("dragged_obj_1", dragged), self.object_asset("base_obj", base)]
