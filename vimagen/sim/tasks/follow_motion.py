"""follow_motion (L4): move an object through the positions shown in a short video of scene frames.

Task Description: "Follow this motion for {dragged_obj}: {frame_0} {frame_1} {frame_2}." The object is an
object image; every frame is a scene image of the table with the object at one point of its motion (frame 0 =
the start).
Randomizations: five points on a circle of radius 0.19 m around (0.5, 0) at 0, 72, ..., 288 degrees; a random
start point, then two steps to a neighbouring point (+-1 along the circle, p 0.5 each, so the motion may come
back to the start); the dragged object (shape from the dragged pool, texture from the partition's dragged
and base textures, i.e. VIMA's 49) at the start point, yaw 0; one distractor of another look at the centre. As
in VIMA, every frame shows a centre object of its own, drawn afresh like the distractor, not the distractor.
Success Conditions: each move done in order, the object within 0.10 m (xy) of the next point. An action that
does not complete the next move fails the episode.
"""
from __future__ import annotations

import math

from vimagen.sim.tasks.base import PlaceGoal, Task, register_task

CENTRE = (0.5, 0.0)
RADIUS = 0.19
NUM_POINTS = 5
NUM_MOVES = 2
POINTS = tuple((CENTRE[0] + RADIUS * math.cos(2 * math.pi * k / NUM_POINTS),
                CENTRE[1] + RADIUS * math.sin(2 * math.pi * k / NUM_POINTS)) for k in range(NUM_POINTS))


@register_task
class FollowMotion(Task):
    name = "follow_motion"
    template = "Follow this motion for {dragged_obj}: {frame_0} {frame_1} {frame_2}."
    group = "one-shot video imitation"
    max_steps = NUM_MOVES
    tolerance = 0.10

    def reset(self):
        p, rng = self.pools, self.rng
        textures = p.dragged_textures + tuple(t for t in p.base_textures if t not in p.dragged_textures)
        shape, texture = self.choice(p.dragged_shapes), self.choice(textures)
        path = [int(rng.integers(NUM_POINTS))]
        for _ in range(NUM_MOVES):
            path.append((path[-1] + int(rng.choice((-1, 1)))) % NUM_POINTS)
        dragged = self.spawn(shape, texture, "dragged", position=POINTS[path[0]], yaw=0.0)
        self.spawn(*self._other_look(dragged, textures), "distractor", position=CENTRE, yaw=0.0)
        self.stages = [[PlaceGoal(dragged.obj_id, POINTS[k], self.tolerance)] for k in path[1:]]
        self.info = {"motion_points": path}
        assets = [self.object_asset("dragged_obj", dragged)]
        for i, k in enumerate(path):
            # Only the picture holds this centre object: no physics step runs while it shares the spot of the
            # workspace distractor, which the picture leaves out.
            look = self._other_look(dragged, textures)
            centre = self.spawn(*look, "scene distractor", position=CENTRE, yaw=0.0)
            shown = [dragged, centre]
            assets.append(self.scene_asset(f"frame_{i}", {dragged.obj_id: (*POINTS[k], 0.0)}, objects=shown,
                                           only=[o.obj_id for o in shown]))
            self.world.remove_object(centre.obj_id)
        self._acted = False
        return self.template, assets

    def _other_look(self, dragged, textures) -> tuple[str, str]:
        while True:
            look = (self.choice(self.pools.dragged_shapes), self.choice(textures))
            if look != (dragged.shape, dragged.texture):
                return look

    def after_action(self, action, moved):
        self._acted = True

    def evaluate(self):
        before = self.stage
        status = super().evaluate()
        if self._acted and not status.done and self.stage == before:
            status.failure = f"move {before + 1} was not done next"
        self._acted = False
        return status
