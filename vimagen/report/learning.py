"""The report of a learning run (`python benchmarks/learn.py --work W`): the learning curves as plots (loss,
held-out accuracy, the first pick's distance to the asked object, closed-loop success) against steps and against
minutes of training, the time split, the before/after tables with Wilson 95 % intervals, and the reports of both
evaluations (report/evaluation.py), written inside this one.

What is read is what learn.py writes: W/report.json (its options, the curve it printed, per-task figures of both
evaluations, the time split), the trainer's states (W/run/trainer_state.json and its checkpoints': the loss of
every logged step, and the training clock of the time budget at each save, which gives the minutes) and the two
evaluations W/eval-untrained and W/eval-trained.
"""
from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from vimagen.report.evaluation import EvalRunView, is_evaluation, read_evaluation, write_evaluation
from vimagen.report.site import ReportError, Site
from vimagen.writers import atomic_path

REPORT = "report.json"  # learn.py's record of a finished loop
EVALS = {"untrained": "eval-untrained", "trained": "eval-trained"}
# The curve's figures, per panel: (log key, label); learn.py's curve holds them as the trainer logged them.
PANELS = (
    ("loss", (("train_loss", "train loss"), ("eval_loss", "held-out loss"), ("eval_coord_loss", "coord-digit loss"))),
    ("accuracy", (("eval_token_accuracy", "held-out token accuracy"),
                  ("eval_coord_accuracy", "coord-digit accuracy"))),
    ("first pick's distance to the asked object (m)", (("eval_pick_distance", "median distance"),
                                                       ("eval_pick_spread", "spread of the picks"))),
    ("closed loop (share of episodes)", (("eval_success", "success"), ("eval_first_parse", "first answer parses"),
                                         ("eval_pick_near", "first pick within 4 cm"))),
)


@dataclass
class LearningView:
    path: Path
    args: dict
    seconds: dict[str, float]  # the time split of learn.py's last invocation, per stage
    curve: list[dict]  # the eval_* entries of the log, with the train loss at their step (learn.py's curve)
    losses: list[tuple[int, float]]  # every logged training loss: (step, loss)
    clock: list[tuple[int, float]]  # (step, seconds of training) at each saved state, from (0, 0)
    figures: dict[str, dict]  # learn.py's per-task figures of each evaluation (n, success, first_parsed)
    evals: dict[str, EvalRunView]

    def minutes(self, step: float) -> float:
        """Minutes of training at `step`: the time budget's clock at the saved states, linear between them."""
        steps, secs = zip(*self.clock)
        if step >= steps[-1]:
            rate = secs[-1] / steps[-1] if steps[-1] else 0.0
            return (secs[-1] + (step - steps[-1]) * rate) / 60
        for (s0, t0), (s1, t1) in zip(self.clock, self.clock[1:]):
            if s0 <= step <= s1:
                return (t0 + (t1 - t0) * (step - s0) / max(s1 - s0, 1)) / 60
        return 0.0


def is_learning_run(path: Path) -> bool:
    return (path / REPORT).is_file() or (path / "learn.log").is_file()


def _spent(state: dict) -> float | None:
    """The seconds the time budget (litevlp_train.callbacks.TimeBudget) had spent when this state was saved; read
    here, not through TimeBudget.spent_in, whose module imports torch and transformers (20 s for one number)."""
    saved = (state.get("stateful_callbacks") or {}).get("TimeBudget")
    saved = saved[0] if isinstance(saved, list) else saved
    return float(saved.get("attributes", {}).get("spent", 0.0)) if saved else None


def read_learning(path: Path) -> LearningView:
    """The learning run in `path`. Raises ReportError for a run learn.py has not finished (no report.json yet) or
    whose records do not read."""
    if not (path / REPORT).is_file():
        raise ReportError(f"learning run {path} has no {REPORT} yet (benchmarks/learn.py writes it at the end); run "
                          f"`python benchmarks/learn.py --work {path}` again to finish it")
    try:
        record = json.loads((path / REPORT).read_text())
        args, seconds, curve = record["args"], record["seconds"], record["curve"]
        figures = {k: record[k] for k in EVALS}
    except (OSError, ValueError, KeyError, TypeError):
        raise ReportError(f"{path / REPORT} is not the record benchmarks/learn.py writes; run it again") from None
    states = [path / "run" / "trainer_state.json", *(path / "run").glob("checkpoint-*/trainer_state.json")]
    losses: dict[int, float] = {}
    clock = {0: 0.0}
    for file in states:
        if not file.is_file():
            continue
        try:
            state = json.loads(file.read_text())
            history, step = state["log_history"], int(state["global_step"])
        except (OSError, ValueError, KeyError, TypeError):
            raise ReportError(f"{file} is not a trainer state; run benchmarks/learn.py again") from None
        losses.update({h["step"]: h["loss"] for h in history if "loss" in h})
        if (spent := _spent(state)) is not None:
            clock[step] = spent
    missing = [name for name in EVALS.values() if not is_evaluation(path / name)]
    if missing:
        raise ReportError(f"learning run {path} has no evaluation {missing[0]}; run benchmarks/learn.py again")
    evals = {k: read_evaluation(path / name) for k, name in EVALS.items()}
    return LearningView(path, args, seconds, curve, sorted(losses.items()), sorted(clock.items()), figures, evals)


def plot_curves(path: Path, run: LearningView, against: str) -> None:
    """The four panels of the learning curve against "step" or "minutes", as one PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = (lambda s: s) if against == "step" else run.minutes
    fig, axes = plt.subplots(2, 2, figsize=(10, 6.4), dpi=110)
    for ax, (title, keys) in zip(axes.flat, PANELS):
        for key, label in keys:
            if key == "train_loss" and run.losses:  # every logged step, not only those of the measurements
                points = run.losses
            else:
                points = [(r["step"], r[key]) for r in run.curve if isinstance(r.get(key), (int, float))]
            points = [(x(s), v) for s, v in points if v is not None and math.isfinite(v)]
            if points:
                ax.plot(*zip(*points), marker="o", markersize=3, label=label)
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("training step" if against == "step" else "minutes of training (time budget's clock)")
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)


@dataclass(frozen=True)
class BeforeAfter:
    partition: str
    task: str
    before: tuple[int, int, float, float]  # successes, n, Wilson low, high
    after: tuple[int, int, float, float]
    first_parsed: str  # learn.py's count of trained first answers that parse, "k/n"


def before_after(run: LearningView) -> list[BeforeAfter]:
    from vimagen.evaluation.summary import wilson

    lines = []
    before, after = run.evals["untrained"].summary, run.evals["trained"].summary
    for p in after.partitions():
        for t in after.tasks():
            a, b = after.get(p, t), before.get(p, t)
            if a is None:
                continue
            bk, bn = (b.successes, b.episodes) if b is not None else (0, 0)
            parsed = run.figures["trained"].get(t, {})
            lines.append(BeforeAfter(p, t, (bk, bn, *wilson(bk, bn)), (a.successes, a.episodes, *a.ci95),
                                     f"{parsed.get('first_parsed', 0)}/{parsed.get('n', 0)}"))
        bk, bn = before.pooled(p)
        ak, an = after.pooled(p)
        parsed = [run.figures["trained"].get(t, {}) for t in after.tasks()]
        first = sum(f.get("first_parsed", 0) for f in parsed), sum(f.get("n", 0) for f in parsed)
        lines.append(BeforeAfter(p, "", (bk, bn, *wilson(bk, bn)), (ak, an, *wilson(ak, an)), f"{first[0]}/{first[1]}"))
    return lines


def write_learning(site: Site, run: LearningView, title: str,
                   on_episode: Callable[[], None] | None = None) -> int:
    """Write both evaluations' reports, the curves and the run's index; returns the episode pages written."""
    new = 0
    for key, name in EVALS.items():
        new += write_evaluation(site.part(name), run.evals[key], f"{title}: {key} ({name})", up="../index.html",
                                on_episode=on_episode)
    for against in ("step", "minutes") if len(run.clock) > 1 else ("step",):  # minutes need a saved clock
        plot_curves(site.path(f"curves-{against}.png"), run, against)
    total = sum(run.seconds.values())
    split = [(stage, s, 100 * s / total if total else 0.0) for stage, s in run.seconds.items()]
    clock = run.clock[-1][1] if len(run.clock) > 1 else None
    site.page("index.html", "learning.html", title=title, run=run, lines=before_after(run), split=split,
              total=total, clock=clock, evals=EVALS)
    return new
