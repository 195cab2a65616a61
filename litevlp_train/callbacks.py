"""What a run measures while it trains, logged through `Trainer.log` (the progress line, tensorboard, wandb see it).

- `HeldOutMetrics`: teacher-forced figures on held-out samples: loss and token accuracy over the answer, and the loss
  and accuracy of the coordinate digits alone (the digits inside `<b>(...)</b>`), which move long before success does.
- `ClosedLoopEval`: a few closed-loop episodes per task with the live model (greedy, as `litevlp:` evaluates):
  success, parse failures, and, for the first action, the pick's distance to the oracle's pick (the asked object's
  position), the share of picks within `near` metres of it, and the spread of the predicted picks.
- `TimeBudget`: stops training (a final model is still written) when the wall-clock budget is spent.
- `ProgressLine` (the rich progress bar and a line per log), `SaveProcessor` (every checkpoint a complete native
  one) and `StartClock` (the first tokens/s figure counts from the first step): what every run adds.

Each figure is an `eval_*` key of the log, so `trainer_state.json` keeps the learning curve.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import torch
from transformers import TrainerCallback
from transformers.trainer_callback import ExportableState

from .constants import IGNORE_INDEX
from .data import ChatEncoder, Encoded
from .trained_on import TrainedOn


def coordinate_mask(tokens: Sequence[str]) -> list[bool]:
    """True for the decimal digits written inside `<b>(` ... `)` (the points and boxes an answer gives); the
    integer part ("0" of "0.344"), which is always the same, is left out. `<b>(` may be one token or several
    (a words tokenizer writes "<b>" and "(" apart)."""
    texts = [tok.replace("Ġ", " ").replace("▁", " ") for tok in tokens]
    inside, mask, written = False, [], ""
    for i, text in enumerate(texts):
        before, written = len(written), written + text
        opened = written.rfind("<b>(")
        if opened >= 0 and opened + 4 > before:  # the opening ends in this token
            inside = True
            mask.append(False)
            continue
        following = texts[i + 1] if i + 1 < len(texts) else ""
        mask.append(inside and text.strip().isdigit() and not following.startswith("."))
        if ")" in text:
            inside = False
    return mask


@dataclass
class Figures:
    """Teacher-forced figures of a batch of samples."""

    loss: float
    accuracy: float
    coord_loss: float
    coord_accuracy: float


class HeldOutMetrics:
    """Teacher-forced loss and accuracy on held-out samples, over the answer and over its coordinate digits."""

    def __init__(self, samples: Sequence[Encoded], collator, encoder: ChatEncoder, batch_size: int = 8):
        self.samples = list(samples)
        self.collator = collator
        self.batch_size = batch_size
        self.tokens = encoder.tokenizer.convert_ids_to_tokens

    @torch.no_grad()
    def __call__(self, model) -> Figures:
        device = next(model.parameters()).device
        sums = torch.zeros(6, dtype=torch.float64)  # loss, right, n, coord loss, coord right, coord n
        for start in range(0, len(self.samples), self.batch_size):
            batch = self.collator(self.samples[start:start + self.batch_size])
            labels = batch.pop("labels")
            batch = {k: v.to(device) for k, v in batch.items()}
            logits = model(**batch).logits.float().cpu()
            logits, target = logits[:, :-1], labels[:, 1:]
            answer = target != IGNORE_INDEX
            coord = torch.zeros_like(answer)
            for i, row in enumerate(target):
                ids = row[answer[i]].tolist()
                coord[i, answer[i]] = torch.tensor(coordinate_mask(self.tokens(ids)), dtype=torch.bool)
            loss = torch.nn.functional.cross_entropy(
                logits.reshape(-1, logits.shape[-1]), target.clamp(min=0).reshape(-1), reduction="none"
            ).reshape(target.shape)
            right = logits.argmax(-1) == target
            for k, m in ((0, answer), (3, coord)):
                sums[k] += float(loss[m].sum())
                sums[k + 1] += float(right[m].sum())
                sums[k + 2] += float(m.sum())
        n, cn = max(float(sums[2]), 1.0), max(float(sums[5]), 1.0)
        return Figures(float(sums[0]) / n, float(sums[1]) / n, float(sums[3]) / cn, float(sums[4]) / cn)


@dataclass
class LoopFigures:
    """Closed-loop figures of a few episodes."""

    episodes: int
    success: float
    parse_failures: float  # share of episodes that ended on an unreadable answer
    first_parse: float  # share of first answers that parse
    pick_distance: float  # metres from the first pick to the oracle's first pick (median)
    pick_near: float  # share of first picks within `near` metres of the oracle's
    pick_spread: float  # metres: the predicted first picks' standard deviation (x and y pooled)
    per_task: dict[str, float]


class ClosedLoop:
    """Closed-loop episodes of `tasks` with a live model: seeds first_seed, first_seed + 1, ... of `partition`, asked
    in `format` with the image order and history the model's record says it was trained on."""

    def __init__(self, encoder: ChatEncoder, tasks: Sequence[str], episodes: int, partition: str = "L1",
                 first_seed: int = 200_000, format: str = "d-inbc", max_steps: int = 8, near: float | None = None,
                 max_new_tokens: int = 96):
        self.encoder, self.tasks, self.episodes = encoder, list(tasks), episodes
        self.partition, self.first_seed, self.format = partition, first_seed, format
        from vimagen.evaluation.first_action import NEAR_M  # "within 4 cm", the rule `vimagen first-actions` reads by

        self.max_steps, self.near, self.max_new_tokens = max_steps, NEAR_M if near is None else near, max_new_tokens
        self._world = None
        self._oracle_picks: dict[tuple[str, int], tuple[float, float] | None] = {}

    def world(self):
        if self._world is None:
            from vimagen.sim.world import World

            self._world = World()
        return self._world

    def oracle_pick(self, task: str, seed: int) -> tuple[float, float] | None:
        """The oracle's first pick (metres) in the same episode: where the asked object is."""
        key = (task, seed)
        if key not in self._oracle_picks:
            from vimagen.sim.episode import run_episode

            episode = run_episode(self.world(), task, self.partition, seed, max_steps=1)
            actions = episode.actions
            self._oracle_picks[key] = tuple(actions[0].pose0_position[:2]) if actions else None
        return self._oracle_picks[key]

    def __call__(self, model) -> LoopFigures:
        from vimagen.evaluation.loop import EvalOptions, evaluate_episode

        from .policy import LiteVLPPolicy

        policy = LiteVLPPolicy.from_model(model, self.encoder, max_new_tokens=self.max_new_tokens)
        # litevlp-m's image order and history as the run's data has them, not EvalOptions' defaults
        layout = policy.record.layout(self.format) if policy.record is not None else {}
        options = EvalOptions(format=self.format, max_steps=self.max_steps, **layout)
        wins, parse_fail, first_ok, dists, picks = 0, 0, 0, [], []
        per_task: dict[str, float] = {}
        for task in self.tasks:
            task_wins = 0
            for k in range(self.episodes):
                seed = self.first_seed + k
                result = evaluate_episode(self.world(), task, self.partition, seed, policy, options)
                task_wins += result.success
                parse_fail += result.parse_failures > 0
                first = result.steps[0] if result.steps else None
                if first is not None and first.action is not None:
                    first_ok += 1
                    pick = tuple(first.action.pose0_position[:2])
                    picks.append(pick)
                    target = self.oracle_pick(task, seed)
                    if target is not None:
                        dists.append(math.dist(pick, target))
            wins += task_wins
            per_task[task] = task_wins / self.episodes
        n = self.episodes * len(self.tasks)
        spread = 0.0
        if len(picks) > 1:
            spread = float(torch.tensor(picks, dtype=torch.float64).std(dim=0).mean())
        dists.sort()
        return LoopFigures(
            n, wins / n, parse_fail / n, first_ok / n,
            dists[len(dists) // 2] if dists else float("nan"),
            sum(d <= self.near for d in dists) / n, spread, per_task,
        )


class EvalDuringTraining(TrainerCallback):
    """Every `every` steps (and at the end), the held-out and closed-loop figures through `Trainer.log`."""

    def __init__(self, every: int, held_out: HeldOutMetrics | None = None, closed_loop: ClosedLoop | None = None):
        self.every = every
        self.held_out = held_out
        self.closed_loop = closed_loop
        self.trainer = None  # set by `attach`: Trainer.log is how the figures reach every logger
        self.done_at = -1

    def attach(self, trainer) -> EvalDuringTraining:
        self.trainer = trainer
        return self

    def on_step_end(self, args, state, control, model=None, **kwargs):
        if self.every > 0 and state.global_step % self.every == 0:
            self.measure(state, model)

    def on_train_end(self, args, state, control, model=None, **kwargs):
        if self.done_at != state.global_step:
            self.measure(state, model)

    def measure(self, state, model) -> dict[str, float]:
        if model is None or self.trainer is None:
            return {}
        self.done_at = state.global_step
        was_training = model.training
        model.eval()
        logs: dict[str, float] = {}
        t0 = time.perf_counter()
        try:
            if self.held_out is not None:
                f = self.held_out(model)
                logs.update(eval_loss=f.loss, eval_token_accuracy=f.accuracy, eval_coord_loss=f.coord_loss,
                            eval_coord_accuracy=f.coord_accuracy)
            if self.closed_loop is not None:
                c = self.closed_loop(model)
                logs.update(eval_success=c.success, eval_parse_failures=c.parse_failures,
                            eval_first_parse=c.first_parse, eval_pick_distance=c.pick_distance,
                            eval_pick_near=c.pick_near, eval_pick_spread=c.pick_spread, eval_episodes=c.episodes)
                logs.update({f"eval_success_{task}": v for task, v in c.per_task.items()})
        finally:
            model.train(was_training)
        logs["eval_seconds"] = time.perf_counter() - t0
        # Every process measures and logs (only the main one writes): `LiteVLPTrainer.log` reduces its figures
        # across processes, a collective that every rank must join, or the others wait for it forever.
        self.trainer.log(logs)
        return logs


class TimeBudget(TrainerCallback, ExportableState):
    """Stop once `minutes` of training have passed (the run's final model is still written).

    The time spent is kept in each checkpoint's trainer_state.json (`stateful_callbacks`), so a run that is stopped
    and resumed trains for the budget it was given in all, not for a fresh budget after every resume.

    A budget that ends before --max_steps also cuts the learning-rate schedule short (the cosine has not decayed), so
    once PROJECT_AFTER of the budget has passed the step rate so far is projected to the budget's end, and a line says
    so when it falls short; the line at the stop says how much of the schedule ran.

    With `fit` (--fit_schedule_to_budget) the schedule is made to end there instead: its horizon (the
    `num_training_steps` of transformers' schedules) becomes the projected last step, the projection is made again
    each REFIT_EVERY of the budget (the closed-loop checks slow the rate down), and training stops at the horizon.
    The horizon is kept in the checkpoints too, so a resumed run goes on with the schedule it had."""

    PROJECT_AFTER = 0.05  # share of the budget (left at the start) after which the step rate is projected, once
    REFIT_EVERY = 0.10  # with fit: share of the budget after which the projection (and the horizon) is made again
    MIN_STEPS = 10  # steps of this process before a projection
    clock = staticmethod(time.perf_counter)  # seconds; tests give it a fake clock

    def __init__(self, minutes: float, spent: float = 0.0, fit: bool = False):
        self.seconds = minutes * 60
        self.spent = spent  # seconds of training before this process began (read from the resumed checkpoint)
        self.fit = fit
        self.horizon: int | None = None  # with fit: the step the schedule ends at, once fitted
        self.t0 = None
        self.first_step = 0
        self.projected: int | None = None  # the projected last step, once made
        self.refit_at = math.inf  # with fit: the elapsed seconds of the next projection

    @classmethod
    def saved(cls, stateful_callbacks: dict) -> dict | None:
        """A saved trainer state's budget attributes (None where the run had no budget)."""
        saved = stateful_callbacks.get(cls.__name__)
        saved = saved[0] if isinstance(saved, list) else saved
        return saved.get("attributes", {}) if saved else None

    @classmethod
    def spent_in(cls, stateful_callbacks: dict) -> float | None:
        """The seconds a saved trainer state's budget had spent (None where the run had no budget)."""
        saved = cls.saved(stateful_callbacks)
        return float(saved.get("spent", 0.0)) if saved is not None else None

    def on_train_begin(self, args, state, control, lr_scheduler=None, **kwargs):
        saved = self.saved(state.stateful_callbacks) or {}
        self.spent = self.spent_in(state.stateful_callbacks) or 0.0  # the checkpoint's clock when resuming
        self.first_step = state.global_step
        self.t0 = self.clock()
        if self.fit:
            if schedule_horizon(lr_scheduler) is None:
                raise RuntimeError(f"--fit_schedule_to_budget: the {args.lr_scheduler_type} schedule has no "
                                   "horizon (arguments.FITTED_SCHEDULES lists those that have one)")
            if saved.get("horizon"):
                self.horizon = int(saved["horizon"])
                set_schedule_horizon(lr_scheduler, self.horizon)

    def elapsed(self) -> float:
        return self.spent + (self.clock() - self.t0 if self.t0 is not None else 0.0)

    def state(self) -> dict:
        return {"args": {"minutes": self.seconds / 60, "fit": self.fit},
                "attributes": {"spent": self.elapsed(), "horizon": self.horizon}}

    def on_step_end(self, args, state, control, lr_scheduler=None, **kwargs):
        if self.t0 is None:
            return
        elapsed = self.elapsed()
        if self.projected is None or elapsed >= self.refit_at:
            self._project(state, elapsed, lr_scheduler)
        at_horizon = self.horizon is not None and state.global_step >= self.horizon
        if elapsed >= self.seconds or at_horizon:
            control.should_training_stop = True
            control.should_save = True
            if not state.is_world_process_zero:
                return
            if at_horizon:
                log_console().print(f"time budget: the schedule fitted to the budget ended at step "
                                    f"{state.global_step:,} after {elapsed / 60:.1f} of {self.seconds / 60:g} minutes "
                                    f"(--max_steps {state.max_steps:,})", highlight=False, markup=False)
            elif state.max_steps and state.global_step < state.max_steps:
                log_console().print(f"time budget: {self.seconds / 60:g} minutes spent at step {state.global_step:,} "
                                    f"of --max_steps {state.max_steps:,} ({100 * state.global_step / state.max_steps:.0f}"
                                    " % of the schedule)", highlight=False, markup=False)

    def _project(self, state, elapsed: float, lr_scheduler) -> None:
        ran, seconds = state.global_step - self.first_step, elapsed - self.spent
        if (ran < self.MIN_STEPS or seconds < self.PROJECT_AFTER * (self.seconds - self.spent) or not state.max_steps
                or elapsed >= self.seconds):
            return
        per_step = seconds / ran
        first = self.projected is None
        self.projected = min(state.max_steps, state.global_step + round(max(0.0, self.seconds - elapsed) / per_step))
        if self.fit:
            self.refit_at = elapsed + self.REFIT_EVERY * self.seconds
            self.horizon = max(self.projected, state.global_step + 1)
            set_schedule_horizon(lr_scheduler, self.horizon)
        if self.projected >= state.max_steps or not state.is_world_process_zero or not (first or self.fit):
            return
        then = ("); the learning-rate schedule now ends there (--fit_schedule_to_budget)" if self.fit else
                ", its learning rate not yet decayed); lower --max_steps to about that or raise --time_budget_minutes")
        log_console().print(
            f"time budget: at {per_step:.2f} s a step the {self.seconds / 60:g}-minute budget ends at about step "
            f"{self.projected:,} of --max_steps {state.max_steps:,} ({100 * self.projected / state.max_steps:.0f} "
            f"% of the schedule{then}", highlight=False, markup=False)


def _fittable(lr_scheduler):
    """The LambdaLR of a transformers schedule (itself, or the one accelerate wraps) whose per-group learning-rate
    functions each are a partial with a horizon (`num_training_steps`); None otherwise."""
    inner = getattr(lr_scheduler, "scheduler", lr_scheduler)
    fns = getattr(inner, "lr_lambdas", None)
    if not fns or not all(isinstance(f, partial) and "num_training_steps" in f.keywords for f in fns):
        return None
    return inner


def schedule_horizon(lr_scheduler) -> int | None:
    """The step a transformers schedule decays to its end at, or None for one without (constant)."""
    inner = _fittable(lr_scheduler)
    return int(inner.lr_lambdas[0].keywords["num_training_steps"]) if inner is not None else None


def set_schedule_horizon(lr_scheduler, horizon: int) -> None:
    """Make a transformers schedule end at `horizon`: the same function with its `num_training_steps` replaced (the
    warm-up stays); the scheduler's next step takes it."""
    inner = _fittable(lr_scheduler)
    inner.lr_lambdas = [partial(f.func, *f.args, **{**f.keywords, "num_training_steps": horizon})
                        for f in inner.lr_lambdas]


def log_console():
    """stdout as rich sees it, but a log file or a pipe gets whole lines (rich would wrap them at 80 columns)."""
    import sys

    from rich.console import Console

    from vimagen.cliutil import LOG_WIDTH

    return Console() if sys.stdout.isatty() else Console(width=LOG_WIDTH, soft_wrap=True)


class ProgressLine(TrainerCallback):
    """A rich progress bar with loss, learning rate, tokens/s and MOC's drop rate (the figures `LiteVLPTrainer.log`
    adds), on the main process."""

    def __init__(self, moc_enabled: bool = True):
        self.moc_enabled = moc_enabled
        self.progress = None
        self.task = None

    def on_train_begin(self, args, state, control, **kwargs):
        if not state.is_world_process_zero:
            return
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

        self.progress = Progress(
            TextColumn("[bold]train"),
            BarColumn(),
            TextColumn("{task.completed}/{task.total}"),
            TextColumn("{task.fields[line]}"),
            TimeElapsedColumn(),
            TimeRemainingColumn(),
            console=log_console(),
        )
        self.progress.start()
        self.task = self.progress.add_task("train", total=state.max_steps, completed=state.global_step, line="")

    def on_step_end(self, args, state, control, **kwargs):
        if self.progress is not None:
            self.progress.update(self.task, completed=state.global_step)

    def on_log(self, args, state, control, logs=None, **kwargs):
        if self.progress is None or not logs:
            return
        parts = [f"epoch {state.epoch or 0:.2f}"]
        if "loss" in logs:
            parts.append(f"loss {logs['loss']:.4f}")
        if "learning_rate" in logs:
            parts.append(f"lr {logs['learning_rate']:.2e}")
        if "tokens_per_second" in logs:
            parts.append(f"{logs['tokens_per_second']:,.0f} tok/s")
        if not self.moc_enabled:
            parts.append("MOC off")
        elif "moc_drop_rate" in logs:
            parts.append(f"MOC drop {logs['moc_drop_rate']:.1%}")
        if "train_loss" in logs:
            parts.append(f"train loss {logs['train_loss']:.4f}")
        parts += [f"{k[5:]} {v:.3g}" for k, v in logs.items() if k.startswith("eval_") and isinstance(v, float)]
        line = " · ".join(parts)
        self.progress.update(self.task, line=line)
        self.progress.console.print(f"[dim]{time.strftime('%H:%M:%S')}[/dim] step {state.global_step}: {line}")

    def on_train_end(self, args, state, control, **kwargs):
        if self.progress is not None:
            self.progress.stop()
            self.progress = None


class SaveProcessor(TrainerCallback):
    """Every checkpoint gets the image processor and processor_config.json next to the tokenizer, so that it is a
    complete native checkpoint by itself."""

    def __init__(self, encoder: ChatEncoder, record: TrainedOn | None = None):
        self.encoder = encoder
        self.record = record  # a LoRA run's (its adapter directories have no model config.json)

    def on_save(self, args, state, control, **kwargs):
        if state.is_world_process_zero:
            from .processor import save_processor

            ckpt = Path(args.output_dir) / f"checkpoint-{state.global_step}"
            if ckpt.is_dir():
                enc = self.encoder
                save_processor(ckpt, enc.tokenizer, enc.image_processor, enc.image_seq_length)
                if self.record is not None:
                    self.record.write(ckpt)


class StartClock(TrainerCallback):
    """Marks the start of training for the first tokens/s figure (`LiteVLPTrainer.start_figures`)."""

    def __init__(self, trainer):
        self.trainer = trainer

    def on_train_begin(self, args, state, control, **kwargs):
        self.trainer.start_figures()
