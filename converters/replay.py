"""Closed-loop replay of converted answers: each step's answer parsed back into an action and executed in the
simulator on the episode's own seed, as LLaRA's evaluation does with a policy's answers."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pyarrow.parquet as pq

from vimagen.records import Action
from vimagen.sim.episode import run_episode
from vimagen.sim.world import World

from .parse import first_action


def read_answers(converted: str | Path) -> dict[str, dict[int, str]]:
    """The answer text of every sample of a converted set, by episode id and step."""
    answers: dict[str, dict[int, str]] = {}
    for shard in sorted(Path(converted).glob("*.parquet")):
        for r in pq.ParquetFile(shard).read(columns=["episode", "step", "conversations"]).to_pylist():
            answers.setdefault(r["episode"], {})[r["step"]] = r["conversations"][1]["value"]
    return answers


@dataclass(frozen=True)
class Replay:
    success: bool
    edge_pick: bool  # a parsed pick point landed on another body than the recorded one (rounding at an edge)


def replay_answers(world: World, row: dict, steps: dict[int, str]) -> Replay:
    """Replay episode `row` (task, partition, seed, actions) with the first action of each step's answer."""
    recorded = [Action.from_row(a) for a in row["actions"]]
    missed: list[int] = []

    def policy(state):
        i = len(state.actions)
        if i not in steps:
            return None
        action = first_action(steps[i])
        if world.top_body_at(*action.pose0_position)[0] != world.top_body_at(*recorded[i].pose0_position)[0]:
            missed.append(i)
        return action

    ok = run_episode(world, row["task"], row["partition"], row["seed"], policy=policy).success
    return Replay(ok, not ok and bool(missed))
