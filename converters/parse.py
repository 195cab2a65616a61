"""Reading answers back into actions, by LLaRA's extraction rules.

Points are all matches of r"\\(.+?,.+?\\)", rotations all matches of r"\\[(-*\\d*)\\]"; step k takes points 2k
and 2k+1 and rotation k, for as many steps as both lists allow. A point (u, v) in image coordinates maps back
to the table through the inverse of LLaRA's front-view mapping, clipped to the workspace; the pick keeps the
identity rotation and the place turns by -r degrees about z (r is written clockwise). Where LLaRA's evaluation
replaces an unreadable step by a random action, this module raises `AnswerError` saying what could not be
read.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

from vimagen.records import IDENTITY, Action, yaw_quaternion

from .geometry import image_to_position

POINT = re.compile(r"\(.+?,.+?\)")
ROTATION = re.compile(r"\[(-*\d*)\]")
OBJECT_TEXT = re.compile(r"<p>(.*?)</p>")


class AnswerError(ValueError):
    """An answer (or one of its steps) that cannot be read as actions."""


@dataclass(frozen=True)
class ParsedStep:
    """One step of an answer as written: image coordinates (0-1) and clockwise degrees."""

    pick: tuple[float, float]
    place: tuple[float, float]
    rotation: float

    def to_action(self) -> Action:
        return Action(
            image_to_position(*self.pick),
            image_to_position(*self.place),
            IDENTITY,
            yaw_quaternion(math.radians(-self.rotation)),
        )


def _point(text: str, step: int) -> tuple[float, float]:
    parts = text[1:-1].split(",")
    if len(parts) != 2:
        raise AnswerError(f"step {step}: point {text!r} does not hold two numbers")
    try:
        u, v = float(parts[0]), float(parts[1])
    except ValueError:
        raise AnswerError(f"step {step}: point {text!r} is not two numbers") from None
    if not (math.isfinite(u) and math.isfinite(v)):
        raise AnswerError(f"step {step}: point {text!r} is not finite")
    return u, v


def _rotation(text: str, step: int) -> float:
    try:
        return float(text)
    except ValueError:
        raise AnswerError(f"step {step}: rotation [{text}] is not a number") from None


def raw_steps(answer: str) -> list[tuple[str, str, str]]:
    """The (pick, place, rotation) texts of each step, as LLaRA pairs them up. Raises AnswerError if none."""
    points = POINT.findall(answer)
    rotations = ROTATION.findall(answer)
    n = min(len(points) // 2, len(rotations))
    if n == 0:
        raise AnswerError(
            f"no action in the answer ({len(points)} points, {len(rotations)} rotations; an action "
            f"needs two points <b>(x, y)</b> and one rotation <r>[r]</r>): {answer[:80]!r}"
        )
    return [(points[2 * k], points[2 * k + 1], rotations[k]) for k in range(n)]


def parse_step(raw: tuple[str, str, str], step: int = 1) -> ParsedStep:
    """One step from its texts; `step` (1-based) names it in the error."""
    return ParsedStep(_point(raw[0], step), _point(raw[1], step), _rotation(raw[2], step))


def parse_answer(answer: str) -> list[ParsedStep]:
    """Every step of an answer. Raises AnswerError when it holds none or any step does not read."""
    return [parse_step(raw, k + 1) for k, raw in enumerate(raw_steps(answer))]


def answer_actions(answer: str) -> list[Action]:
    """Every step of an answer as an Action (metres, xyzw quaternions)."""
    return [s.to_action() for s in parse_answer(answer)]


def first_step(answer: str) -> ParsedStep:
    """The first step of an answer as written; later steps that do not read do not matter. Raises AnswerError
    when the first step does not read."""
    return parse_step(raw_steps(answer)[0])


def first_action(answer: str) -> Action:
    """The first step of an answer, what a single-step policy (LLaRA's "s" mode) executes; later steps that do
    not read do not matter. Raises AnswerError when the first step does not read."""
    return first_step(answer).to_action()


def named_object(answer: str) -> str | None:
    """The object text of the answer's first step: the first <p>...</p> before its first point."""
    first_point = POINT.search(answer)
    match = OBJECT_TEXT.search(answer[: first_point.start()] if first_point else answer)
    return match.group(1) if match else None
