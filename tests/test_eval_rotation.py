"""Rotation text: every rotate / twist answer states the prompt's angle (quaternions read back normalised)."""
import json
import math
import re

import numpy as np
from typer.testing import CliRunner

from converters.actions import rotation_degrees
from converters.episodes import read_episodes, shard_paths
from converters.samples import main_samples
from detectors import ExactDetector
from vimagen.cli import app
from vimagen.records import Action, yaw_quaternion

ROTATION = re.compile(r"<r>\[(-?\d+)\]</r>")


def test_whole_degree_turns_survive_float32_storage():
    for degrees in range(-179, 181):
        stored = tuple(float(np.float32(v)) for v in yaw_quaternion(math.radians(degrees)))
        assert rotation_degrees(Action((0.5, 0.0), (0.5, 0.0), pose1_rotation=stored)) == degrees
    assert rotation_degrees(Action((0.5, 0.0), (0.5, 0.0), pose1_rotation=yaw_quaternion(math.radians(29.6)))) == 29


def test_every_rotate_and_twist_answer_equals_the_prompts_angle(tmp_path):
    out = tmp_path / "rot"
    result = CliRunner().invoke(app, ["generate", "--tasks", "rotate,twist", "--n", "12", "--out", str(out)])
    assert result.exit_code == 0, result.output
    checked = 0
    for shard in shard_paths(out):
        for ep in read_episodes(shard, full=True):
            angle = json.loads(ep.row["task_info"])["angle_in_degree"]
            if ep.task == "rotate":
                assert f" {angle} degrees" in ep.prompt
            for sample in main_samples(ep, "d-inbc", ExactDetector(), answer="single"):
                (said,) = ROTATION.findall(sample.answer)
                # clockwise degrees; twist turns the short way round (210 clockwise is written -150)
                assert (int(said) - angle) % 360 == 0, (ep.key, sample.answer)
                checked += 1
    assert checked >= 12
