"""novel_adj: learn a made-up adjective from three pictured pairs, then move the object it picks out.

Task Description: "{demo_blicker_obj_1} is {novel_adj} than {demo_less_blicker_obj_1}. ... (three pairs) Put
the {adv}{novel_adj} {dragged_obj} into the {base_obj}." The word and "less " (adv) are text; the demo
objects, the dragged object and the base are object images, the last two in neutral grey and the dragged one
at normal height, so that only the demo pairs tell which of two look-alike objects is meant.
Randomizations: the word from daxer, blicker, modier, kobar; its meaning drawn afresh each episode: shorter
or taller (z scale U(0.3, 0.4) against that + 2.0) or lighter or darker colour (light and dark variant of
one texture); "less " with p 0.5. Base shape and texture from the base pools; one dragged shape (no block)
and one texture from the dragged textures that have dark variants, with the darks; the dragged object and
its look-alike (same shape, opposite height or shade) at free spots. Each demo pair has its own shape and
texture.
Success Conditions: the dragged object (the one with the adjective, or with less of it after "less ") within
0.10 m of the base; failure if the look-alike is within 0.10 m of the base, the dragged object is put within
0.10 m of the look-alike, or it leaves the workspace.
"""
from __future__ import annotations

from vimagen.sim.tasks._novel import (
    GROUP,
    Adjective,
    adjective_pools,
    demo_infos,
    draw_adjective,
    neutral_asset,
    spawn_clear,
    vima_failure,
)
from vimagen.sim.tasks.base import PlaceGoal, SceneError, Task, register_task

N_SUPPORTS = 3
SUPPORTS = "".join(f"{{demo_blicker_obj_{i}}} is {{novel_adj}} than {{demo_less_blicker_obj_{i}}}. "
                   for i in range(1, N_SUPPORTS + 1))
INSTRUCTION = "Put the {adv}{novel_adj} {dragged_obj} into the {base_obj}."
CLEARANCE = 0.02  # extra centre distance beyond the tolerance between objects at the start
GEOMETRIC_TRIES = 10


@register_task
class NovelAdj(Task):
    name = "novel_adj"
    template = SUPPORTS + INSTRUCTION
    group = GROUP
    max_steps = 3
    tolerance = 0.10
    turn_to_base = True  # as VIMA's oracle
    num_geometric_distractors = 0

    def reset(self):
        adj = draw_adjective(self)
        pools = adjective_pools(self.pools)
        clear = self.tolerance + CLEARANCE
        base = self.spawn(self.choice(pools.base_shapes), self.choice(pools.base_textures), "base")
        shape = self.choice(pools.dragged_shapes)
        look, other = adj.dragged_and_confusion(self.choice(pools.dragged_textures))
        dragged = spawn_clear(self, shape, look.texture, "dragged", scale=look.scale, min_distance=clear)
        spawn_clear(self, shape, other.texture, "distractor", scale=other.scale, min_distance=clear)
        geometric = [s for s in pools.dragged_shapes + pools.base_shapes if s not in (shape, base.shape)]
        for _ in range(self.num_geometric_distractors):
            self._geometric_distractor(geometric, pools.dragged_textures + pools.base_textures, clear)
        self.stages = [[PlaceGoal(dragged.obj_id, (0.0, 0.0), self.tolerance, target_obj=base.obj_id)]]
        assets = []
        for i, (holder, less) in enumerate(demo_infos(self, adj, pools, N_SUPPORTS), 1):
            assets += [self.object_asset(f"demo_blicker_obj_{i}", holder),
                       self.object_asset(f"demo_less_blicker_obj_{i}", less)]
        assets += [neutral_asset(self, "dragged_obj", dragged),
                   neutral_asset(self, "base_obj", base)]
        self.info = {"novel_adj": adj.word, "adjective": adj.meaning, "adv": adj.adv,
                     "short_ratio": adj.short_ratio}
        return self.prompt(adj), assets

    def _geometric_distractor(self, shapes, textures, clear: float) -> None:
        """One distractor of another shape; as in VIMA, shape and texture are redrawn if it finds no room."""
        for _ in range(GEOMETRIC_TRIES):
            try:
                spawn_clear(self, self.choice(shapes), self.choice(textures), "distractor",
                            min_distance=clear, tries=10)
                return
            except SceneError:
                continue
        raise SceneError("no room for the geometric distractors")

    def prompt(self, adj: Adjective) -> str:
        """The prompt with the word and adv written in."""
        return self.template.replace("{adv}", adj.adv).replace("{novel_adj}", adj.word)

    def failure(self):
        return vima_failure(self)
