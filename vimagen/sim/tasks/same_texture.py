"""same_texture: put every object with the base's texture into the base.

Task Description: "Put all objects with the same texture as {base_obj} into it." The base is an object image in
its real texture.
Randomizations: base shape and texture from the base pools; two targets of any dragged shape (the shorter block
in place of the block, as in VIMA) in the base's texture; one distractor of any dragged shape in a dragged-pool
texture that no target has; every object clear of the base, free positions, random yaws.
Success Conditions: both targets within 0.125 m (0.0875 m for the bowl) of the base centre, in any order;
failure if the distractor gets that close to the base or a target is put onto the distractor.
"""
from __future__ import annotations

from vimagen.sim.tasks._scenes import FillBaseTask, fill_shapes
from vimagen.sim.tasks.base import register_task


@register_task
class SameTexture(FillBaseTask):
    name = "same_texture"
    template = "Put all objects with the same texture as {base_obj} into it."
    group = "visual reasoning"

    def looks(self, base_shape, base_texture):
        p = self.pools
        shapes = fill_shapes(p)
        targets = [(self.choice(shapes), base_texture) for _ in range(2)]
        distractor = (self.choice(shapes), self.choice([t for t in p.dragged_textures if t != base_texture]))
        return targets, distractor
