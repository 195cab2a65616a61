"""scene_understanding: find, by the scene picture, which object of a named texture goes into a named base.

Task Description: "Put the {dragged_texture} object in {scene} into the {base_texture} object." The two
textures are written as words; the scene is a picture of the table with the dragged object (at another pose
than in the workspace) and one scene distractor of another texture; the base is not in it.
Randomizations: base from the base pools, dragged object from the dragged pools, the two textures different;
one workspace distractor: half the time another dragged shape in the dragged texture, else a second base of the
same shape in another texture (from the dragged and base texture pools); the scene distractor's shape and
texture from the union of the pools (texture other than the dragged one); free positions, random yaws.
Success Conditions: the dragged object within 0.10 m of the base centre; failure if the distractor gets within
0.10 m of the base or the dragged object is put onto (or into) the distractor.
"""
from __future__ import annotations

from vimagen.sim.tasks._scenes import POSE_ATTEMPTS, GoalTask, clearance, far_from, sample_pose, spawn_at
from vimagen.sim.tasks.base import PlaceGoal, SceneError, register_task

HOLLOW_BASES = ("frame", "square")  # VIMA's hollow rule applies to these bases only in this task
DISTRACTOR_TRIES = 10


@register_task
class SceneUnderstanding(GoalTask):
    name = "scene_understanding"
    template = "Put the {dragged_texture} object in {scene} into the {base_texture} object."
    group = "simple object manipulation"
    max_steps = 3
    tolerance = 0.10

    def reset(self):
        p, w, tol = self.pools, self.world, self.tolerance
        base_texture, dragged_texture = self.choice(p.base_textures), self.choice(p.dragged_textures)
        while base_texture == dragged_texture:
            base_texture, dragged_texture = self.choice(p.base_textures), self.choice(p.dragged_textures)
        base_shape = self.choice(p.base_shapes)
        base = spawn_at(self, base_shape, base_texture, "base", sample_pose(self, base_shape))
        shape = self.choice(p.dragged_shapes)
        ok = far_from([w.xy(base.obj_id)], [self._hollow(base_shape, shape)])
        dragged = spawn_at(self, shape, dragged_texture, "dragged", sample_pose(self, shape, ok))
        all_textures = p.dragged_textures + p.base_textures
        distractor = kind = None
        for _ in range(DISTRACTOR_TRIES):  # VIMA flips the coin again when the drawn kind finds no room
            if self.rng.random() < 0.5:
                kind = "dragged"
                d_shape = self.choice([s for s in p.dragged_shapes if s != shape])
                d_texture = dragged_texture
                ok = far_from([w.xy(base.obj_id), w.xy(dragged.obj_id)],
                              [self._hollow(base_shape, d_shape), tol + 0.01])
            else:
                kind = "base"
                d_shape = base_shape
                d_texture = self.choice([t for t in all_textures if t != base_texture])
                ok = far_from([w.xy(dragged.obj_id)], [max(self._hollow(d_shape, shape), tol + 0.01)])
            try:
                pose = sample_pose(self, d_shape, ok, attempts=POSE_ATTEMPTS // DISTRACTOR_TRIES)
            except SceneError:
                continue
            distractor = spawn_at(self, d_shape, d_texture, "distractor", pose)
            break
        if distractor is None:
            raise SceneError("no free spot for the workspace distractor")
        self.dragged, self.base, self.distractor = dragged, base, distractor
        self.stages = [[PlaceGoal(dragged.obj_id, (0.0, 0.0), tol, target_obj=base.obj_id)]]
        self.info = {"dragged_texture": dragged_texture, "base_texture": base_texture, "distractor": kind}
        prompt = self.template.replace("{dragged_texture}", dragged_texture).replace("{base_texture}", base_texture)
        return prompt, [self._scene(dragged, all_textures)]

    @staticmethod
    def _hollow(base_shape: str, shape: str) -> float:
        return clearance(base_shape, shape) if base_shape in HOLLOW_BASES else 0.0

    def _scene(self, dragged, all_textures):
        """The dragged object at a new free pose on an otherwise empty table, with one scene distractor."""
        p, w = self.pools, self.world
        saved = {i: w.pose(i) for i in w.bodies}
        for k, i in enumerate(saved):
            w.set_pose(i, (10.0 + k, 10.0, 0.5))  # far outside both cameras and the free-spot sampler's table
        pose = sample_pose(self, dragged.shape)
        w.set_pose(dragged.obj_id, pose[:2], yaw=pose[2])
        shape = self.choice(p.dragged_shapes + p.base_shapes)
        texture = self.choice([t for t in all_textures if t != dragged.texture])
        extra = spawn_at(self, shape, texture, "scene distractor", sample_pose(self, shape))
        asset = self.scene_asset("scene", objects=[dragged, extra])
        w.remove_object(extra.obj_id)
        for i, pose in saved.items():
            w.bc.resetBasePositionAndOrientation(i, pose.position, pose.rotation)
        return asset

    def step_failure(self):
        return self.workspace_failure() or self.distractor_failure(
            [self.distractor.obj_id], [self.base.obj_id], [self.dragged.obj_id], self.tolerance)
