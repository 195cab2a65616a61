"""One recorded action as LLaRA's text: the object moved, its start and end in image coordinates, the turn."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from vimagen.records import IDENTITY, Action

from .episodes import DatasetError, EpisodeRecord, ObjectName
from .geometry import position_to_image
from .parse import OBJECT_TEXT
from .templates import ACTION


def rotation_degrees(action: Action) -> int:
    """LLaRA's turn of an action, with the arithmetic of its conversion notebook: each stored float32 xyzw
    quaternion through scipy's `Rotation.from_quat(q).as_euler("xyz", degrees=True)` (which normalises it), the z
    angle of pose1 minus that of pose0, truncated toward zero by `int`.

    Counter-clockwise seen from above is positive; the text writes its negative (clockwise degrees). Being
    LLaRA's arithmetic it keeps LLaRA's quirk: a 30 degree turn stored as float32 reads 29.9999996 and truncates
    to 29, so the text says what LLaRA's notebook says about the same stored action, sample for sample.
    """
    quats = np.array([action.pose0_rotation, action.pose1_rotation], dtype=np.float32)  # as action.pkl stores them
    quats[np.linalg.norm(quats, axis=1) == 0] = IDENTITY  # no rotation at all (scipy refuses a zero quaternion)
    start, end = Rotation.from_quat(quats.astype(np.float64)).as_euler("xyz", degrees=True)[:, 2]
    return int(end - start)


def action_text(action: Action, obj: ObjectName | None, end_effector: str) -> str:
    """ "Pick up the <p>..</p> at <b>(x0, y0)</b>, rotate <r>[r]</r> degrees, and drop it at <b>(x1, y1)</b>."
    (or the sweep sentence). `obj` None writes "object", as LLaRA's evaluation does for its own history."""
    x0, y0 = position_to_image(*action.pose0_position)
    x1, y1 = position_to_image(*action.pose1_position)
    # The spatula never turns: VIMA records identity rotations for sweeps, so LLaRA's sweeps all read [0].
    rot = 0 if end_effector == "spatula" else -rotation_degrees(action)
    name = obj.text if obj is not None else "object"
    return ACTION[end_effector].format(obj=name, x0=x0, y0=y0, rot=rot, x1=x1, y1=y1)


def moved_object(episode: EpisodeRecord, step: int) -> ObjectName:
    """The object action `step` moved: the one the oracle recorded (actions[step].obj_id)."""
    obj = episode.object(episode.actions[step].obj_id)
    if obj is None:
        raise DatasetError(
            f"episode {episode.key}: action {step} names object {episode.actions[step].obj_id}, which "
            "is not among the episode's objects; regenerate the dataset with a recorder that keeps "
            "actions[i].obj_id"
        )
    return obj


def episode_action_texts(episode: EpisodeRecord) -> list[str]:
    """The text of every action of the episode, each naming the object it moved."""
    return [
        action_text(a, moved_object(episode, i), episode.end_effector) for i, a in enumerate(episode.actions)
    ]


def anonymise(text: str) -> str:
    """History form of an action text: every "<p>...</p>" becomes the word "object"."""
    return OBJECT_TEXT.sub("object", text)


def written_action_text(pick: tuple[float, float], place: tuple[float, float], rotation: float,
                        end_effector: str) -> str:
    """The history text of an action given as image coordinates and clockwise degrees (an answer's own numbers,
    so the history repeats what the policy wrote; the object is "object")."""
    rot = 0 if end_effector == "spatula" else (int(rotation) if float(rotation).is_integer() else rotation)
    return ACTION[end_effector].format(obj="object", x0=pick[0], y0=pick[1], rot=rot, x1=place[0], y1=place[1])
