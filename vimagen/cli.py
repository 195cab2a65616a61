"""The `vimagen` command line."""
from __future__ import annotations

import time
from pathlib import Path

import typer
from rich import box
from rich.console import Console
from rich.table import Table

from vimagen.sim.partitions import DEFAULT_SEED, PARTITION_TASKS, PARTITIONS, check_partition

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
    from vimagen.sim.episode import check_task
    from vimagen.sim.tasks import TASKS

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


@app.command()
def tasks() -> None:
    """List the registered tasks: group, end effector, step budget, partitions and prompt template."""
    from vimagen.sim.tasks import TASKS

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
    n: int = typer.Option(100, help="Total number of successful episodes, spread evenly over the tasks "
                                     "(the first n % tasks, in the order given, get one more)."),
    seed: int = typer.Option(None, help="First seed (default: 0 for train, 200000 for L1-L4)."),
    partition: str = typer.Option("train", help="train, L1, L2, L3 or L4."),
    out: Path = typer.Option(Path("data/vima"), help="Output directory. The same command again resumes an "
                                                     "interrupted run; other options are refused."),
    workers: int = typer.Option(None, help="Worker processes, each with its own PyBullet world (default: every "
                                           "core); with --backend ray, the CPUs of the local Ray it starts."),
    backend: str = typer.Option("local", help="local (worker processes) or ray (Ray tasks; the ray extra)."),
    ray_address: str = typer.Option(None, help="Ray cluster to run on (default: start a local Ray)."),
    shard_index: int = typer.Option(0, help="Which part of a job split with --num-shards this run makes "
                                            "(e.g. $SLURM_ARRAY_TASK_ID)."),
    num_shards: int = typer.Option(1, help="Split the job into this many independent runs; `vimagen merge` "
                                           "joins their outputs."),
    unit_size: int = typer.Option(50, help="Episodes per shard (this decides the seeds, like --seed)."),
    overwrite: bool = typer.Option(False, help="Replace an output made with other options."),
) -> None:
    """Run the oracle and record successful episodes as Parquet shards, in parallel and resumably."""
    from vimagen.generation.backends import make_backend
    from vimagen.generation.generate import GenerationError, Job, run_job
    from vimagen.generation.manifest import load_manifest
    from vimagen.generation.progress import GenerationProgress
    from vimagen.recorder import GenerationConfig

    try:
        check_partition(partition)
        names = parse_tasks(tasks, partition)
        if n < 1:
            raise UsageError(f"--n must be at least 1 (got {n})")
        job = Job(GenerationConfig(names, partition, n, DEFAULT_SEED[partition] if seed is None else seed),
                  unit_size, shard_index, num_shards)
        runner = make_backend(backend, workers, ray_address)
    except (UsageError, ValueError) as err:
        fail(str(err))
    display = GenerationProgress(console, job)
    t0 = time.perf_counter()
    already: list[bool] = []

    def start(manifest) -> None:
        already.append(manifest.complete)
        display.start(manifest)

    try:
        try:
            manifest = run_job(out, job, runner, overwrite, on_start=start, on_event=display.event)
        finally:
            display.stop()
    except ValueError as err:
        fail(str(err))
    except GenerationError as err:
        fail(f"{err}; finished units are kept: run the same command again to resume", code=1)
    except KeyboardInterrupt:
        try:
            kept = load_manifest(out)
            what = f"with {kept.episodes} episodes in {len(kept.units)} of {kept.units_planned} shards"
        except ValueError:
            what = "before the first shard"
        fail(f"interrupted {what}; run the same command again to resume", code=130)
    tried = sum(r.seeds_tried for r in manifest.units.values())
    part = f" (shard {shard_index} of {num_shards}: `vimagen merge` joins them)" if num_shards > 1 else ""
    done = "was already complete: nothing to do" if already[0] else \
        f"this run took {time.perf_counter() - t0:.1f} s"
    console.print(f"{out} holds {manifest.episodes} episodes ({manifest.actions} actions){part}; {done}; "
                  f"oracle success {100 * manifest.episodes / max(tried, 1):.1f}%")


@app.command()
def stats(dataset: Path = typer.Argument(..., help="A generated dataset directory.")) -> None:
    """Episodes and actions per task and partition, oracle successes and failures, sizes."""
    from vimagen.generation.stats import COLUMNS, dataset_stats, rows

    try:
        result = dataset_stats(dataset)
    except FileNotFoundError as err:
        fail(str(err))
    table = Table(title=str(dataset), box=box.SIMPLE_HEAD, pad_edge=False)
    for col in COLUMNS:
        table.add_column(col, justify="left" if col in ("task", "partition") else "right", no_wrap=True)
    for i, row in enumerate(rows(result)):
        table.add_row(*row, end_section=i == len(result.groups) - 1)
    (console if console.is_terminal else Console(width=140)).print(table)  # pipes and files get every column
    m = result.manifest
    if m is not None:
        state = "complete" if m.complete else f"incomplete: {len(m.units)} of {m.units_planned} shards"
        console.print(f"{state}; made by: {m.command}", highlight=False, soft_wrap=True)
    for reason, count in result.total().reasons.most_common(5):
        console.print(f"  failure x{count}: {reason}", highlight=False)


@app.command()
def validate(dataset: Path = typer.Argument(..., help="A generated (or converted) dataset directory.")) -> None:
    """Check every shard (schema, images, T+1 observations, actions in the workspace) and the manifest."""
    from vimagen.generation.validate import validate as check

    if not dataset.is_dir():
        fail(f"dataset {dataset} does not exist")
    problems = check(dataset)
    for problem in problems:
        err_console.print(problem, highlight=False, soft_wrap=True, markup=False)
    if problems:
        fail(f"{dataset}: {len(problems)} problem{'s' if len(problems) > 1 else ''}", code=1)
    console.print(f"{dataset}: valid")


@app.command()
def merge(
    out: Path = typer.Argument(..., help="The merged dataset directory (must not exist yet)."),
    inputs: list[Path] = typer.Argument(..., help="The outputs of every --shard-index of one command."),
) -> None:
    """Join the outputs of one job split with --shard-index/--num-shards into one dataset."""
    from vimagen.generation.merge import merge as join

    try:
        manifest = join(out, inputs)
    except ValueError as err:
        fail(str(err))
    console.print(f"merged {len(inputs)} outputs into {out}: {manifest.episodes} episodes in "
                  f"{len(manifest.units)} shards")


@app.command()
def show(
    dataset: Path = typer.Argument(..., help="A generated dataset directory or one shard."),
    episode: int = typer.Option(0, help="Index of the episode (in shard order)."),
    out: Path = typer.Option(Path("episode.png"), help="Where to write the contact sheet (PNG)."),
) -> None:
    """Draw one episode as a contact sheet: prompt, prompt assets, every observation, actions drawn on them."""
    from vimagen.dataset import load_episode
    from vimagen.show import contact_sheet, write_png

    try:
        row = load_episode(dataset, episode)
    except (FileNotFoundError, IndexError, ValueError) as err:
        fail(str(err))
    write_png(out, contact_sheet(row))
    console.print(f"wrote {out} ({row['episode_id']}: {len(row['actions'])} actions)")


# Conversion commands live with the converters; their modules import nothing heavy until a command runs.
from converters.cli import convert as _convert  # noqa: E402
from converters.cli import export as _export

app.command("convert")(_convert)
app.command("export")(_export)

# Closed-loop evaluation commands live with the evaluation package.
from vimagen.evaluation.cli import eval_command as _eval  # noqa: E402
from vimagen.evaluation.cli import sweep_command as _sweep  # noqa: E402

app.command("eval")(_eval)
app.command("sweep")(_sweep)


def main() -> None:  # pragma: no cover
    app()


if __name__ == "__main__":  # pragma: no cover
    main()
