"""novel_adj_and_noun (L4): novel_adj with made-up names for the dragged object and the base.

Task Description: "This is a {N1} {dragged_obj}." and "This is a {N2} {base_obj}." in random order, then
novel_adj's three demo sentences, then "Put the {adv}{novel_adj} {N1} into the {N2}."; nouns, the word and
adv are text, the dragged object and the base neutral grey object images.
Randomizations: as novel_adj, plus two nouns from dax, blicket, wug, zup and two geometric distractors:
shapes from the dragged and base pools other than the base's and the dragged object's (base shapes are
fixed), textures from the dragged and base texture pools.
Success Conditions: the dragged object within 0.10 m of the base; failure if a distractor (the look-alike or
a geometric one) is within 0.10 m of the base, the dragged object is put within 0.10 m of one, or it leaves
the workspace.
"""
from __future__ import annotations

from vimagen.sim.tasks._novel import Adjective, noun_definitions
from vimagen.sim.tasks.base import register_task
from vimagen.sim.tasks.novel_adj import INSTRUCTION, SUPPORTS, NovelAdj

NOUN_DEFINITIONS = ("This is a {novel_name_dragged_obj} {dragged_obj}. "
                    "This is a {novel_name_base_obj} {base_obj}. ")


@register_task
class NovelAdjAndNoun(NovelAdj):
    name = "novel_adj_and_noun"
    template = (NOUN_DEFINITIONS + SUPPORTS + INSTRUCTION.replace("{dragged_obj}", "{novel_name_dragged_obj}")
                .replace("{base_obj}", "{novel_name_base_obj}"))
    num_geometric_distractors = 2

    def prompt(self, adj: Adjective) -> str:
        definitions, dragged_noun, base_noun = noun_definitions(self, "dragged_obj")
        self.info.update(novel_name_dragged_obj=dragged_noun, novel_name_base_obj=base_noun)
        rest = (SUPPORTS + INSTRUCTION).replace("{dragged_obj}", dragged_noun)
        rest = rest.replace("{base_obj}", base_noun)
        return definitions + " " + rest.replace("{adv}", adj.adv).replace("{novel_adj}", adj.word)
