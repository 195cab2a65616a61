"""Where the first action of each evaluated episode went, against the oracle's in the same scene.

A success rate says that episodes fail, not why. The first action says most of it: the scene is the one the
oracle sees (it is drawn from (task, partition, seed) alone), so the oracle, played again on the same seed, tells
which object is to move first and where it goes. Each episode's first answer is then read twice:

- **picked**: where the pick landed. On the oracle's first object, on another object the oracle moves later (an
  order mistake, or a valid other first object where the order is free, as in rearrange), on an object the oracle
  leaves where it is (a wrong choice), or on no object (a localisation miss). "On" means within `NEAR_M` of the
  object's centre; where several objects are that near (an object in a container), the first class wins.
- **named**: which object the answer's text names (LLaRA's "Pick up the <p>{texture} {shape}</p> at ...") in the
  same four classes, the last being a name that is no object of the scene.

The two readings apart separate choosing (the name) from finding (the pick). Pushes (the spatula tasks) start
behind the objects, not on one, so their episodes are counted as pushes and only their errors are given: metres
from the first pick (push start) to the oracle's and from the first place (push end) to the oracle's.
"""
from __future__ import annotations

import json
import statistics
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from converters.parse import named_object
from vimagen.evaluation.run import EVAL_META, EvalConfig, EvalError, finished, plan
from vimagen.evaluation.run import read_rows as run_read_rows
from vimagen.records import Episode, ObjectInfo

NEAR_M = 0.04  # a pick within this distance of an object's centre is on it (the training loop's "within 4 cm")
FIRST, LATER, LEFT, NONE = "the oracle's first", "moved later", "left in place", "none"
CLASSES = (FIRST, LATER, LEFT, NONE)  # of both readings, in this order in every table
UNPARSED, PUSH = "unparsed", "push"
COLUMNS = ("task", "partition", "seed", "success", "step_records")
MARK = "<!-- written by vimagen first-actions from"  # the first line of its --out, then the evaluations (JSON)


@dataclass(frozen=True)
class FirstAction:
    """One episode's first action against the oracle's: `picked` and `named` are one of CLASSES, or UNPARSED (no
    action was read), or PUSH (a spatula task); the errors are None when no action was read."""

    task: str
    partition: str
    seed: int
    success: bool
    picked: str
    named: str
    pick_error_m: float | None
    place_error_m: float | None
    on_named: bool | None = None  # the pick within NEAR_M of the object the text names (None: it names none here)


def _class(obj: ObjectInfo | None, oracle: Episode) -> str:
    if obj is None:
        return NONE
    moved = [a.obj_id for a in oracle.actions]
    return FIRST if moved and moved[0] == obj.obj_id else LATER if obj.obj_id in moved else LEFT


def _best(objects: Iterable[ObjectInfo], oracle: Episode) -> str:
    return min((_class(o, oracle) for o in objects), key=CLASSES.index, default=NONE)


def _picked(point: np.ndarray, oracle: Episode, starts: dict[int, tuple[float, float]]) -> str:
    """The class of the pick: the best class among the objects whose centre lies within NEAR_M (an object resting
    in a container shares its centre, and suction takes the one on top: the moved one)."""
    return _best((o for o in oracle.objects if o.obj_id in starts
                  and np.linalg.norm(point - np.asarray(starts[o.obj_id])) <= NEAR_M), oracle)


def attribute(row: dict, oracle: Episode, starts: dict[int, tuple[float, float]]) -> FirstAction:
    """The first action of one evaluation row (COLUMNS of an evaluation shard) against the oracle's episode of the
    same task, partition and seed; `starts` holds each object's (x, y) before the first action (an ObjectInfo's
    pose_before is where the task placed it, which for goal tasks such as rearrange is the goal)."""
    key = (row["task"], row["partition"], row["seed"], bool(row["success"]))
    steps = row["step_records"] or []
    action = steps[0]["action"] if steps else None
    if action is None or not oracle.actions:
        return FirstAction(*key, UNPARSED, UNPARSED, None, None)
    pick, place = np.asarray(action["pose0_position"]), np.asarray(action["pose1_position"])
    first = oracle.actions[0]
    errors = (float(np.linalg.norm(pick - np.asarray(first.pose0_position[:2]))),
              float(np.linalg.norm(place - np.asarray(first.pose1_position[:2]))))
    if oracle.end_effector == "spatula":
        return FirstAction(*key, PUSH, PUSH, *errors)
    text = named_object(steps[0]["answer"] or "")
    like_named = [o for o in oracle.objects if o.description == text and o.obj_id in starts]
    named = _best(like_named, oracle)  # the best of like-named objects
    on_named = any(np.linalg.norm(pick - np.asarray(starts[o.obj_id])) <= NEAR_M for o in like_named) \
        if like_named else None
    return FirstAction(*key, _picked(pick, oracle, starts), named, *errors, on_named)


def read_rows(directory: str | Path) -> list[dict]:
    """The COLUMNS of every episode of a finished evaluation (`vimagen eval --out`), every shard as eval.json
    recorded it. Raises EvalError naming what is missing."""
    out = Path(directory)
    try:
        config = EvalConfig.from_dict(json.loads((out / EVAL_META).read_text())["config"])
    except (OSError, ValueError, KeyError, TypeError):
        raise EvalError(f"{out} is not an evaluation (no readable {EVAL_META}); run `vimagen eval --out {out}` "
                        "first") from None
    units = plan(config)
    if not finished(out, config, units):
        raise EvalError(f"{out} is not a finished evaluation; run the same `vimagen eval` again to finish it")
    return run_read_rows(out, units, list(COLUMNS))


def oracle_episode(world, task: str, partition: str, seed: int) -> tuple[Episode, dict[int, tuple[float, float]]]:
    """The oracle's episode of (task, partition, seed) and every object's (x, y) before its first action."""
    from vimagen.sim.episode import run_episode

    starts: dict[int, tuple[float, float]] = {}

    def oracle(state):
        if not state.actions:
            starts.update({o.obj_id: tuple(world.pose(o.obj_id).position[:2]) for o in world.objects})
        return state.task.oracle()

    return run_episode(world, task, partition, seed, policy=oracle), starts


def first_actions(rows: Iterable[dict], world=None, oracles: dict | None = None) -> list[FirstAction]:
    """Each row's first action against the oracle's, played again in `world` (a new one by default). `oracles`
    keeps the oracle's episodes by (task, partition, seed) across calls: evaluations on the same seeds share them."""
    from vimagen.sim.world import World

    world = world or World()
    oracles = {} if oracles is None else oracles
    found = []
    for r in rows:
        key = (r["task"], r["partition"], r["seed"])
        if key not in oracles:
            oracles[key] = oracle_episode(world, *key)
        found.append(attribute(r, *oracles[key]))
    return found


@dataclass(frozen=True)
class TaskFirstActions:
    """One task's counts: episodes, picked and named per class (UNPARSED and PUSH included), median errors."""

    task: str
    episodes: int
    picked: dict[str, int]
    named: dict[str, int]
    pick_error_m: float | None
    place_error_m: float | None
    on_named: int = 0  # first picks on the object their answer names
    naming: int = 0  # first answers that name an object of the scene


def by_task(actions: Sequence[FirstAction]) -> list[TaskFirstActions]:
    """Per task in the order first seen, then "all"."""
    tasks = list(dict.fromkeys(a.task for a in actions))
    groups = [(t, [a for a in actions if a.task == t]) for t in tasks] + [("all", list(actions))]
    return [TaskFirstActions(t, len(g), dict(Counter(a.picked for a in g)), dict(Counter(a.named for a in g)),
                             _median([a.pick_error_m for a in g]), _median([a.place_error_m for a in g]),
                             sum(a.on_named is True for a in g), sum(a.on_named is not None for a in g))
            for t, g in groups]


def _median(values: Iterable[float | None]) -> float | None:
    kept = [v for v in values if v is not None]
    return statistics.median(kept) if kept else None


def markdown(tables: Sequence[TaskFirstActions], title: str = "") -> str:
    """Two tables: picked and named per class (counts of n), with the median errors beside the first."""
    def counts(t: TaskFirstActions, which: dict[str, int]) -> list[str]:
        cells = [str(which.get(c, 0)) for c in CLASSES]
        extra = ", ".join(f"{which[k]} {k}" for k in (UNPARSED, PUSH) if which.get(k))
        return cells + [extra]

    def metres(v: float | None) -> str:
        return "" if v is None else f"{v:.3f}"

    head = " | ".join(CLASSES)
    lines = [f"First actions{': ' + title if title else ''} (on: within {NEAR_M * 100:.0f} cm of the object's centre)",
             "", f"| task | n | picked on: {head} | other | median pick / place error (m) |",
             "|---|---|" + "---|" * (len(CLASSES) + 2)]
    for t in tables:
        name = f"**{t.task}**" if t.task == "all" else t.task
        lines.append(f"| {name} | {t.episodes} | " + " | ".join(counts(t, t.picked))
                     + f" | {metres(t.pick_error_m)} / {metres(t.place_error_m)} |")
    lines += ["", f"| task | n | named: {head} | other | picked on the named object |",
              "|---|---|" + "---|" * (len(CLASSES) + 2)]
    for t in tables:
        name = f"**{t.task}**" if t.task == "all" else t.task
        lines.append(f"| {name} | {t.episodes} | " + " | ".join(counts(t, t.named))
                     + f" | {t.on_named} of {t.naming} |")
    return "\n".join(lines) + "\n"
