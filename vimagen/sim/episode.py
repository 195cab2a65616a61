"""Run one episode: build the scene of (task, partition, seed), then act with the oracle or a policy."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from vimagen.records import Action, Episode, Observation, PromptAsset, Status
from vimagen.rng import episode_rng
from vimagen.sim import effectors
from vimagen.sim.partitions import PARTITION_TASKS, check_partition, pools
from vimagen.sim.tasks import TASKS, SceneError, Task
from vimagen.sim.tasks.base import DEFAULT_ORACLE_STYLE
from vimagen.sim.world import World


@dataclass
class EpisodeState:
    """What a policy sees before each action."""

    task: Task
    prompt: str
    prompt_assets: list[PromptAsset]
    observations: list[Observation]
    actions: list[Action]


Policy = Callable[[EpisodeState], Action | None]


def check_task(task: str, partition: str = "train") -> str:
    check_partition(partition)
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}; run `vimagen tasks` to list the {len(TASKS)} tasks")
    if task not in PARTITION_TASKS[partition]:
        raise ValueError(f"task {task!r} is not part of partition {partition}; it defines "
                         f"{', '.join(PARTITION_TASKS[partition])}")
    return task


def make_task(world: World, task: str, partition: str, seed: int,
              oracle_style: str = DEFAULT_ORACLE_STYLE) -> Task:
    world.reset(TASKS[task].end_effector)
    return TASKS[task](world, episode_rng(task, partition, seed), pools(partition), oracle_style)


def run_episode(world: World, task: str, partition: str, seed: int, policy: Policy | None = None,
                max_steps: int | None = None, oracle_style: str = DEFAULT_ORACLE_STYLE,
                observe_last: bool = True) -> Episode:
    """Play one episode. With no policy the task's oracle acts (in `oracle_style`, see tasks.base.ORACLE_STYLES;
    the scene does not depend on it). A policy returning None ends the episode.

    With `observe_last` False, the world is observed only when another action is to be asked for: the scene after
    the episode's last action is not rendered (success is read from the poses, never from the frames), and the
    episode holds T observations for T actions instead of T + 1.

    Scene-building failures (no free spot) come back as an unsuccessful episode with its reason.
    """
    check_task(task, partition)
    t = make_task(world, task, partition, seed, oracle_style)
    try:
        prompt, assets = t.reset()
    except SceneError as err:
        return Episode(task, partition, seed, "", [], [], [], t.end_effector, [], False, f"scene: {err}")
    world.settle()
    observations = [world.observe()]
    actions: list[Action] = []
    status: Status = t.evaluate()
    budget = max_steps if max_steps is not None else t.max_steps
    while not status.done and len(actions) < budget:
        state = EpisodeState(t, prompt, assets, observations, actions)
        action = t.oracle() if policy is None else policy(state)
        if action is None:
            break
        moved = effectors.execute(world, action, t.end_effector)
        actions.append(action)
        t.after_action(action, moved)
        status = t.evaluate()  # reads poses only, so it may come before the frames
        if observe_last or (not status.done and len(actions) < budget):
            observations.append(world.observe())
    failure = status.failure
    if not status.success and failure is None:
        failure = "step budget spent" if len(actions) >= budget else "policy stopped"
    return Episode(task, partition, seed, prompt, assets, observations, actions, t.end_effector,
                   world.finalize_objects(), status.success, failure, dict(t.info))
