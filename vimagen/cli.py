"""The `vimagen` command line."""
from __future__ import annotations

import shlex
import sys
import time
from pathlib import Path

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, ProgressColumn, TextColumn, TimeRemainingColumn
from rich.table import Table
from rich.text import Text

from . import GENERATOR_VERSION
from .partitions import DEFAULT_SEED, PARTITION_TASKS, PARTITIONS, check_partition

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                  help="Generate VIMA-style tabletop robot data and the conversation datasets trained on it.")
console = Console()
err_console = Console(stderr=True)


class UsageError(Exception):
    """A mistake in the command's input: reported as one line, exit code 2."""


def fail(message: str, code: int = 2) -> None:
    err_console.print(f"[bold red]error:[/] {message}", highlight=False, soft_wrap=True)
    raise typer.Exit(code)


def parse_tasks(spec: str, partition: str) -> tuple[str, ...]:
    from .episode import check_task

    from .tasks import TASKS

    if spec.strip() == "all":
        return tuple(t for t in PARTITION_TASKS[partition] if t in TASKS)
    names = tuple(t.strip() for t in spec.split(",") if t.strip())
    if not names:
        raise UsageError("--tasks is empty; give a comma list of task names or 'all'")
    for name in names:
        check_task(name, partition)
    if len(set(names)) != len(names):
        raise UsageError("--tasks names a task twice")
    return names


class _RateColumn(ProgressColumn):
    def render(self, task) -> Text:
        done, elapsed = task.fields.get("tried", 0), task.elapsed or 0.0
        ok = task.completed
        rate = f"{ok / elapsed:5.1f} ep/s" if elapsed > 0 else "  -  ep/s"
        success = f"{100 * ok / done:5.1f}% ok" if done else "   -  ok"
        return Text(f"{rate}  {success}")


@app.command()
def tasks() -> None:
    """List the registered tasks: group, end effector, step budget, partitions and prompt template."""
    from .tasks import TASKS

    table = Table(title="vimagen tasks")
    for col in ("task", "group", "end effector", "steps", *PARTITIONS, "prompt template"):
        table.add_column(col, overflow="fold")
    for name, cls in TASKS.items():
        marks = ["x" if name in PARTITION_TASKS[p] else "" for p in PARTITIONS]
        table.add_row(name, cls.group, cls.end_effector, str(cls.max_steps), *marks, cls.template)
    console.print(table)


@app.command()
def generate(
    tasks: str = typer.Option("all", help="Comma list of task names, or 'all' (every task of the partition)."),
    n: int = typer.Option(100, help="Total number of successful episodes, spread evenly over the tasks."),
    seed: int = typer.Option(None, help="First seed (default: 0 for train, 200000 for L1-L4)."),
    partition: str = typer.Option("train", help="train, L1, L2, L3 or L4."),
    out: Path = typer.Option(Path("data/vima"), help="Output directory (must not exist yet)."),
) -> None:
    """Run the oracle and record successful episodes as Parquet shards."""
    from .generate import UnitResult, plan, run_unit
    from .recorder import GenerationConfig, write_json_atomic
    from .world import World

    try:
        check_partition(partition)
        names = parse_tasks(tasks, partition)
        if n < 1:
            raise UsageError(f"--n must be at least 1 (got {n})")
        if out.exists() and (not out.is_dir() or any(out.iterdir())):
            raise UsageError(f"output {out} already exists; choose another --out or remove it")
    except (UsageError, ValueError) as err:
        fail(str(err))
    config = GenerationConfig(names, partition, n, DEFAULT_SEED[partition] if seed is None else seed)
    units = plan(config)
    out.mkdir(parents=True, exist_ok=True)
    results: list[UnitResult] = []
    t0 = time.perf_counter()
    world = World()
    columns = (TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(), _RateColumn(),
               TimeRemainingColumn())
    with Progress(*columns, console=console, transient=False) as progress:
        bar = progress.add_task("episodes", total=n, tried=0)

        def tick(success: bool) -> None:
            progress.update(bar, advance=1 if success else 0,
                            tried=progress.tasks[bar].fields["tried"] + 1)

        for unit in units:
            progress.update(bar, description=unit.task)
            results.append(run_unit(unit, out, config, world, on_episode=tick))
        progress.update(bar, description="episodes")
    world.close()
    meta = summarize(config, results, time.perf_counter() - t0)
    write_json_atomic(out / "meta.json", meta)
    tried = sum(r.seeds_tried for r in results)
    console.print(f"wrote {meta['episodes']} episodes ({meta['actions']} actions) to {out} in "
                  f"{meta['seconds']:.1f} s; oracle success {100 * meta['episodes'] / max(tried, 1):.1f}%")


def summarize(config, results, seconds: float) -> dict:
    per_task: dict[str, dict] = {}
    for r in results:
        t = per_task.setdefault(r.unit.task, {"episodes": 0, "actions": 0, "seeds_tried": 0, "failures": []})
        t["episodes"] += r.episodes
        t["actions"] += r.actions
        t["seeds_tried"] += r.seeds_tried
        t["failures"] += [{"seed": s, "reason": why} for s, why in r.failures]
    return {
        "generator_version": GENERATOR_VERSION,
        "config": config.to_dict(),
        "command": " ".join(shlex.quote(a) for a in ["vimagen", *sys.argv[1:]]),
        "episodes": sum(r.episodes for r in results),
        "actions": sum(r.actions for r in results),
        "seconds": round(seconds, 3),
        "tasks": per_task,
        "shards": sorted(r.unit.shard_name for r in results),
    }


@app.command()
def show(
    dataset: Path = typer.Argument(..., help="A generated dataset directory or one shard."),
    episode: int = typer.Option(0, help="Index of the episode (in shard order)."),
    out: Path = typer.Option(Path("episode.png"), help="Where to write the contact sheet (PNG)."),
) -> None:
    """Draw one episode as a contact sheet: prompt, prompt assets, every observation, actions drawn on them."""
    from .dataset import load_episode
    from .show import contact_sheet, write_png

    try:
        row = load_episode(dataset, episode)
    except (FileNotFoundError, IndexError, ValueError) as err:
        fail(str(err))
    write_png(out, contact_sheet(row))
    console.print(f"wrote {out} ({row['episode_id']}: {len(row['actions'])} actions)")


def main() -> None:  # pragma: no cover
    app()


if __name__ == "__main__":  # pragma: no cover
    main()
