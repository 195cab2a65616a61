"""same_shape: put every object with the base's profile (square-like or circle-like) into the base.

Task Description: "Put all objects with the same profile as {base_obj} into it." The base is an object image.
Randomizations: base shape and texture from the base pools; two targets whose shape has the base's profile
(with VIMA's pools: shorter blocks for square-like bases, rings for the bowl, rounds for the pan), each with a
texture from the dragged pool; one distractor of another profile, in a dragged-pool texture that no target has;
every object clear of the base, free positions, random yaws.
Success Conditions: both targets within 0.125 m (0.0875 m for the bowl) of the base centre, in any order;
failure if the distractor gets that close to the base or a target is put onto the distractor.
"""
from __future__ import annotations

from vimagen.sim.shapes import SHAPES
from vimagen.sim.tasks._scenes import FillBaseTask, fill_shapes
from vimagen.sim.tasks.base import register_task


@register_task
class SameShape(FillBaseTask):
    name = "same_shape"
    template = "Put all objects with the same profile as {base_obj} into it."
    group = "visual reasoning"

    def looks(self, base_shape, base_texture):
        p = self.pools
        profile = SHAPES[base_shape].profile
        shapes = fill_shapes(p)
        matching = [s for s in shapes if SHAPES[s].profile == profile]
        others = [s for s in shapes if SHAPES[s].profile != profile]
        targets = [(self.choice(matching), self.choice(p.dragged_textures)) for _ in range(2)]
        used = {t for _, t in targets}
        distractor = (self.choice(others), self.choice([t for t in p.dragged_textures if t not in used]))
        return targets, distractor
