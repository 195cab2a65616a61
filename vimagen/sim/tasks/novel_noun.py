"""novel_noun: learn two made-up nouns from pictures, then put one named object into the other.

Task Description: "This is a {N1} {dragged_obj_1}." and "This is a {N2} {base_obj}." in random order, joined
by a space, then " Put a {N1} into a {N2}." The nouns are text; the dragged object and the base are object
images in neutral grey (shape only: the workspace objects keep their textures).
Randomizations: nouns N1 != N2 from dax, blicket, wug, zup and the order of the definitions; base shape and
texture from the base pools, the dragged object from the dragged pools; one distractor whose shape is
neither the dragged nor the base shape (from both shape pools; base shapes are fixed), texture from both
texture pools; free spots, random yaws.
Success Conditions: the dragged object within 0.10 m of the base; failure if the distractor is within 0.10 m
of the base, the dragged object is put within 0.10 m of the distractor, or it leaves the workspace.
"""
from __future__ import annotations

from vimagen.sim.tasks._novel import GROUP, neutral_asset, noun_definitions, spawn_clear, vima_failure
from vimagen.sim.tasks.base import PlaceGoal, Task, register_task

CLEARANCE = 0.02  # extra centre distance beyond the tolerance between objects at the start


@register_task
class NovelNoun(Task):
    name = "novel_noun"
    # The two definitions come in random order in each prompt.
    template = ("This is a {novel_name_dragged_obj} {dragged_obj_1}. "
                "This is a {novel_name_base_obj} {base_obj}. "
                "Put a {novel_name_dragged_obj} into a {novel_name_base_obj}.")
    group = GROUP
    max_steps = 3
    tolerance = 0.10
    turn_to_base = True  # as VIMA's oracle

    def reset(self):
        p = self.pools
        clear = self.tolerance + CLEARANCE
        base = self.spawn(self.choice(p.base_shapes), self.choice(p.base_textures), "base")
        shape = self.choice(p.dragged_shapes)
        dragged = spawn_clear(self, shape, self.choice(p.dragged_textures), "dragged", min_distance=clear)
        others = [s for s in p.dragged_shapes + p.base_shapes if s not in (shape, base.shape)]
        other_shape, other_texture = self.choice(others), self.choice(p.dragged_textures + p.base_textures)
        spawn_clear(self, other_shape, other_texture, "distractor", min_distance=clear)
        self.stages = [[PlaceGoal(dragged.obj_id, (0.0, 0.0), self.tolerance, target_obj=base.obj_id)]]
        definitions, dragged_noun, base_noun = noun_definitions(self, "dragged_obj_1")
        self.info = {"novel_name_dragged_obj": dragged_noun, "novel_name_base_obj": base_noun}
        prompt = f"{definitions} Put a {dragged_noun} into a {base_noun}."
        return prompt, [neutral_asset(self, "dragged_obj_1", dragged),
                        neutral_asset(self, "base_obj", base)]

    def failure(self):
        return vima_failure(self)
