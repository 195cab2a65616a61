"""follow_order: repeat the stacking moves shown in a short video of scene frames.

Task Description: "Stack objects in this order {frame_0} {frame_1} {frame_2}." Every frame is a scene image of the
three objects (the distractor is not shown): the start, then the scene after each of two moves.
Randomizations: one dragged shape for all three objects, three distinct dragged textures; they stand at x = 0.5,
y = -0.25, 0, 0.25 with yaw 0; the two moves (from one position's top object onto another position) are drawn
uniformly from all valid sequences; one distractor of another shape at a free spot.
Success Conditions: each move done in order, the moved object within 0.10 m (xy) of its stack position. An action
that does not complete the next move fails the episode (strict order).
"""
from __future__ import annotations

import itertools

from vimagen.sim.partitions import ALL_TEXTURES
from vimagen.sim.tasks.base import PlaceGoal, Task, register_task

POSITIONS = ((0.5, -0.25), (0.5, 0.0), (0.5, 0.25))
NUM_MOVES = 2


def move_sequences(n_positions: int = len(POSITIONS), n_moves: int = NUM_MOVES) -> list[tuple]:
    """All sequences of (from, to) moves that never take from an empty position (one object per position first)."""
    moves = [(i, j) for i in range(n_positions) for j in range(n_positions) if i != j]
    valid = []
    for seq in itertools.product(moves, repeat=n_moves):
        counts = [1] * n_positions
        for i, j in seq:
            if counts[i] == 0:
                break
            counts[i] -= 1
            counts[j] += 1
        else:
            valid.append(seq)
    return valid


@register_task
class FollowOrder(Task):
    name = "follow_order"
    template = "Stack objects in this order {frame_0} {frame_1} {frame_2}."
    group = "one-shot video imitation"
    max_steps = 4
    tolerance = 0.10
    default_dragged_textures = ALL_TEXTURES  # VIMA's follow_order draws from all 49 where a level gives no set

    def reset(self):
        p = self.pools
        shape = self.choice(p.dragged_shapes)
        textures = self.choice(self.dragged_textures, size=len(POSITIONS))
        stacks = [[self.spawn(shape, t, "dragged", position=xy, yaw=0.0)] for xy, t in zip(POSITIONS, textures)]
        blocks = [s[0] for s in stacks]
        others = [s for s in p.dragged_shapes if s != shape]
        self.spawn(self.choice(others), self.choice(self.dragged_textures), "distractor")
        sequence = self.choice(move_sequences())
        height = blocks[0].size[2]
        frames = [self._frame_poses(stacks, height)]
        for i, j in sequence:
            obj = stacks[i].pop()
            stacks[j].append(obj)
            self.stages.append([PlaceGoal(obj.obj_id, POSITIONS[j], self.tolerance)])
            frames.append(self._frame_poses(stacks, height))
        self.info = {"moves": [list(m) for m in sequence]}
        assets = [self.scene_asset(f"frame_{k}", poses, objects=blocks, only=[b.obj_id for b in blocks])
                  for k, poses in enumerate(frames)]
        self._acted = False  # set by after_action: the next evaluate checks that the move was the next one
        return self.template, assets

    @staticmethod
    def _frame_poses(stacks, height) -> dict[int, tuple]:
        return {obj.obj_id: (*POSITIONS[j], height * (k + 0.5), 0.0)
                for j, stack in enumerate(stacks) for k, obj in enumerate(stack)}

    def after_action(self, action, moved):
        self._acted = True

    def evaluate(self):
        before = self.stage
        status = super().evaluate()
        if self._acted and not status.done and self.stage == before:
            status.failure = f"move {before + 1} was not done next (strict order)"
        self._acted = False
        return status
