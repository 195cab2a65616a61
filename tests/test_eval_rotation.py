"""Rotation text: LLaRA's notebook arithmetic on the stored float32 quaternions, and the oracle's commanded turns."""
import json
import math
import re

import numpy as np
from scipy.spatial.transform import Rotation
from typer.testing import CliRunner

from converters.actions import action_text, rotation_degrees
from converters.episodes import read_episodes, shard_paths
from converters.samples import main_samples
from detectors import ExactDetector
from vimagen.cli import app
from vimagen.records import Action, yaw_quaternion

ROTATION = re.compile(r"<r>\[(-?\d+)\]</r>")
_SIN15, _COS15 = np.float32(math.sin(math.radians(15))), np.float32(math.cos(math.radians(15)))


def llara_degrees(q0, q1) -> int:
    """convert_vima.ipynb's get_image_corr_action, written out: one quaternion at a time, as action.pkl holds it."""
    e1 = Rotation.from_quat(np.asarray(q0, dtype=np.float32)).as_euler("xyz", degrees=True)
    e2 = Rotation.from_quat(np.asarray(q1, dtype=np.float32)).as_euler("xyz", degrees=True)
    return int(e2[-1] - e1[-1])


def turn(q0, q1) -> Action:
    return Action((0.5, 0.0), (0.5, 0.0), tuple(map(float, q0)), tuple(map(float, q1)))


def test_rotation_arithmetic_on_the_boundary_cases():
    identity = (0.0, 0.0, 0.0, 1.0)
    # 30 degrees whose stored float32 quaternion reads 29.9999996: one ulp less of z. Truncation gives 29.
    low30 = (0.0, 0.0, float(np.nextafter(_SIN15, np.float32(0))), float(_COS15))
    assert 29.99999 < math.degrees(2 * math.atan2(low30[2], low30[3])) < 30.0
    assert rotation_degrees(turn(identity, low30)) == 29
    # the float32 quaternion of exactly 30 degrees reads 30.0000002: 30
    assert rotation_degrees(turn(identity, np.float32(yaw_quaternion(math.radians(30))))) == 30
    # -150 reads -149.9999998: truncated toward zero, -149 (the text says 149 clockwise)
    minus150 = np.float32(yaw_quaternion(math.radians(-150)))
    assert rotation_degrees(turn(identity, minus150)) == -149
    assert "<r>[149]</r>" in action_text(turn(identity, minus150), None, "suction")
    assert rotation_degrees(turn(identity, identity)) == 0
    assert rotation_degrees(turn((0.0, 0.0, 0.0, 0.0), identity)) == 0  # a zero quaternion is no rotation
    # 359: the difference of two Euler angles is not wrapped (from -179.5 to +179.5)
    q0, q1 = (np.float32(yaw_quaternion(math.radians(a))) for a in (-179.5, 179.5))
    assert rotation_degrees(turn(q0, q1)) == 359
    assert "<r>[-359]</r>" in action_text(turn(q0, q1), None, "suction")
    # an un-normalised stored quaternion is normalised first, as scipy does in the notebook
    assert rotation_degrees(turn(identity, 2 * np.float32(yaw_quaternion(math.radians(-90))))) == -90
    for q in (low30, minus150, q1, np.float32(yaw_quaternion(math.radians(61.7)))):
        assert rotation_degrees(turn(identity, q)) == llara_degrees(identity, q)


def test_whole_range_equals_the_notebooks_arithmetic():
    rng = np.random.default_rng(0)
    for a0, a1 in rng.uniform(-180, 180, size=(400, 2)):
        q0, q1 = (np.float32(yaw_quaternion(math.radians(a))) for a in (a0, a1))
        assert rotation_degrees(turn(q0, q1)) == llara_degrees(q0, q1)


def test_rotate_and_twist_record_the_commanded_turn(tmp_path):
    out = tmp_path / "rot"
    result = CliRunner().invoke(app, ["generate", "--tasks", "rotate,twist", "--n", "8", "--out", str(out)])
    assert result.exit_code == 0, result.output
    checked = 0
    for shard in shard_paths(out):
        for ep in read_episodes(shard, full=True):
            angle = json.loads(ep.row["task_info"])["angle_in_degree"]
            commanded = np.float32(yaw_quaternion(-math.radians(angle)))  # clockwise: a negative turn about +z
            for action in ep.actions:
                assert np.array_equal(np.float32(action.pose1_rotation), commanded), (ep.key, action)
            for sample in main_samples(ep, "d-inbc", ExactDetector(), answer="single"):
                (said,) = ROTATION.findall(sample.answer)
                step = ep.actions[sample.step]
                assert int(said) == -llara_degrees(step.pose0_rotation, step.pose1_rotation), (ep.key, sample.answer)
                assert int(said) in (angle, angle - 1), (ep.key, sample.answer)
                checked += 1
    assert checked >= 8  # four episodes of each task, every action of each
