"""The `vimagen eval` and `vimagen sweep` commands (registered on the `vimagen` app in vimagen/cli.py)."""
from __future__ import annotations

import os
from pathlib import Path

import typer

PARTITIONS_HELP = "Comma list of partitions (L1, L2, L3, L4; train also works)."
POLICY_HELP = ("oracle, detector-oracle, openai:URL (an OpenAI-compatible server, with --model), "
               "litevlp:CHECKPOINT, or package.module:callable (your own `fn(request) -> str`).")


def _fail(message: str, code: int = 2) -> None:
    from vimagen.cli import fail

    fail(message, code)


def _split(spec: str | None) -> tuple[str, ...] | None:
    if spec is None or spec.strip() in ("", "all"):
        return None
    return tuple(dict.fromkeys(s.strip() for s in spec.split(",") if s.strip()))


def _policy_options(model, seed, timeout, retries) -> dict:
    return {"model": model, "seed": seed, "timeout": timeout, "retries": retries}


class _Progress:
    """A rich progress bar over episodes, advanced as units finish."""

    def __init__(self, label: str):
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

        from vimagen.cli import console

        self.progress = Progress(TextColumn(label), BarColumn(), MofNCompleteColumn(), TextColumn("{task.fields[ok]}"),
                                 TimeRemainingColumn(), console=console, transient=True)
        self.task = None
        self.successes = 0

    def start(self, total: int, done: int) -> None:
        self.progress.start()
        self.task = self.progress.add_task("eval", total=total, completed=done, ok="")

    def unit(self, result) -> None:
        self.successes += result.successes
        self.progress.update(self.task, advance=result.episodes, ok=f"{self.successes} successes this run")

    def stop(self) -> None:
        self.progress.stop()


def _run(out: Path, config, workers: int, options: dict, label: str):
    from vimagen.evaluation.policies import PolicyError
    from vimagen.evaluation.run import EvalError, run_eval

    display = _Progress(label)
    try:
        try:
            return run_eval(out, config, workers=max(1, workers), policy_options=options, on_start=display.start,
                            on_unit=display.unit)
        finally:
            display.stop()
    except (EvalError, PolicyError, ValueError) as err:
        _fail(str(err))
    except KeyboardInterrupt:
        _fail(f"interrupted; finished shards are kept in {out}: run the same command again to resume", code=130)


def eval_command(
    policy: str = typer.Option(..., "--policy", help=POLICY_HELP),
    partitions: str = typer.Option("L1,L2,L3,L4", help=PARTITIONS_HELP),
    episodes: int = typer.Option(20, help="Episodes per task and partition (seeds 200000, 200001, ...)."),
    tasks: str = typer.Option("all", help="Comma list of tasks to evaluate (default: each partition's list)."),
    format: str = typer.Option("d-inbc", "--format", help="Request format: d-inbc, inbc, litevlp-s, litevlp-m."),
    out: Path = typer.Option(..., "--out", help="Output directory; the same command again resumes it."),
    model: str = typer.Option(None, help="openai: the served model's name (default: the server's first)."),
    max_steps: int = typer.Option(8, help="At most this many actions per episode (LLaRA: 8)."),
    on_parse_error: str = typer.Option("fail", help="fail (the episode fails, recorded) or random (LLaRA's "
                                                    "random action; still counted)."),
    noise: str = typer.Option("", help="Detector noise, e.g. loc=0.5,drop=0.1 (kinds: loc, scale, drop, "
                                       "spurious, label)."),
    noise_on: str = typer.Option("prompt,observations", help="Which descriptions the noise degrades."),
    image_order: str = typer.Option("collection", help="litevlp-m: collection or interleaved."),
    max_history: int = typer.Option(4, help="litevlp-m: at most this many earlier observations."),
    workers: int = typer.Option(min(2, os.cpu_count() or 1), help="Processes, each with its own policy and world."),
    seed: int = typer.Option(0, help="Seed handed to the policy factory (for policies that sample)."),
    timeout: float = typer.Option(60.0, help="openai: seconds per request before it is retried."),
    retries: int = typer.Option(2, help="openai: retries of a failed request."),
) -> None:
    """Evaluate a policy in closed loop on the evaluation partitions: success per task and partition."""
    from detectors import NoiseError, parse_noise
    from vimagen.cli import console
    from vimagen.evaluation.run import EvalConfig, EvalError
    from vimagen.evaluation.summary import summarise, table

    try:
        spec = parse_noise(noise, noise_on)
        config = EvalConfig(policy, tuple(s.strip() for s in partitions.split(",") if s.strip()), episodes,
                            _split(tasks), model, format, max_steps, on_parse_error, spec.text(), spec.on,
                            image_order, max_history)
    except (EvalError, NoiseError) as err:
        _fail(str(err))
    run = _run(out, config, workers, _policy_options(model, seed, timeout, retries), "eval")
    summary = summarise(run.rows, config)
    console.print(table(summary))
    pf = sum(r.parse_failures for r in summary.results)
    budget = sum(len(r.budget_spent) for r in summary.results)
    what = "was already complete" if run.already_complete else f"took {run.seconds:.1f} s"
    console.print(f"{len(run.rows)} episodes, {pf} parse failures, {budget} spent the step budget; this run {what}; "
                  f"wrote {out}/summary.json and summary.md", highlight=False)
