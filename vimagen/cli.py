"""The `vimagen` command line.

Every command reports a mistake in its input, an unusable path (a file in the way, read-only or full storage) or
a damaged input as one line on stderr and a non-zero exit, never a traceback (VIMAGEN_DEBUG=1 shows it).
"""
from __future__ import annotations

import json
import signal
import sys
import time
from pathlib import Path

import typer
from rich import box
from rich.table import Table

from vimagen import __version__

# The shared helpers (vimagen/cliutil.py), importable from here too.
from vimagen.cliutil import (  # noqa: F401
    LOG_WIDTH,
    SEED_MAX,
    Stopped,
    UsageError,
    check_apart,
    check_out_path,
    check_seed,
    check_workers,
    check_writable_cache,
    console,
    err_console,
    fail,
    note,
    one_line_errors,
    os_error_line,
    plural,
    real_path,
)
from vimagen.sim.partitions import DEFAULT_SEED, PARTITION_TASKS, PARTITIONS, check_partition

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                  rich_markup_mode=None,  # click's plain help: no "<bool>" column, one-line usage errors
                  help="Generate VIMA-style tabletop robot data and the conversation datasets trained on it.")


def _version(value: bool) -> None:
    if value:
        console.print(f"vimagen {__version__}")
        raise typer.Exit()


@app.callback()
def _root(version: bool = typer.Option(False, "--version", callback=_version, is_eager=True, metavar="",
                                       help="Print the version and exit.")) -> None:
    """Generate VIMA-style tabletop robot data and the conversation datasets trained on it."""


def check_dataset_dir(path: Path, command: str) -> None:
    """`stats` and `validate` take a directory of `vimagen generate`: say what was given instead."""
    if path.is_file():
        raise UsageError(f"{path} is one shard, not a dataset directory; give its directory: vimagen {command} "
                         f"{path.parent}")
    if not path.exists():
        raise UsageError(f"dataset {path} does not exist; give a directory made by `vimagen generate`")
    if not path.is_dir():
        raise UsageError(f"{path} is not a directory; give a directory made by `vimagen generate`")
    try:
        kind = json.loads((path / "eval.json").read_text()).get("kind")
    except (OSError, ValueError, AttributeError):
        kind = None
    if kind == "evaluation":
        raise UsageError(f"{path} is an evaluation output (`vimagen eval`), not a generated dataset: its results are "
                         f"in summary.md and summary.json; `vimagen show {path}` draws its episodes")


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
@one_line_errors()
def tasks(as_json: bool = typer.Option(False, "--json", metavar="", help="One JSON list of the tasks, for programs."),
          ) -> None:
    """List the registered tasks: group, end effector, step budget, partitions and prompt template."""
    from vimagen.sim.tasks import TASKS

    records = [{"task": name, "group": cls.group, "end_effector": cls.end_effector, "max_steps": cls.max_steps,
                "partitions": [p for p in PARTITIONS if name in PARTITION_TASKS[p]], "template": cls.template}
               for name, cls in TASKS.items()]
    if as_json:
        sys.stdout.write(json.dumps(records, indent=2) + "\n")
        return
    if not console.is_terminal:  # a pipe or a file: tab-separated, whole names, one task a line
        sys.stdout.write("\t".join(("task", "group", "end_effector", "steps", *PARTITIONS, "template")) + "\n")
        for r in records:
            marks = ["x" if p in r["partitions"] else "" for p in PARTITIONS]
            sys.stdout.write("\t".join((r["task"], r["group"], r["end_effector"], str(r["max_steps"]), *marks,
                                        r["template"])) + "\n")
        return
    table = Table(title="vimagen tasks")
    for col in ("task", "group", "end effector", "steps", *PARTITIONS, "prompt template"):
        table.add_column(col, overflow="fold")
    for r in records:
        marks = ["x" if p in r["partitions"] else "" for p in PARTITIONS]
        table.add_row(r["task"], r["group"], r["end_effector"], str(r["max_steps"]), *marks, r["template"])
    console.print(table)


@app.command()
@one_line_errors(resumable=True)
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
    ray_address: str = typer.Option(None, help="Ray cluster to run on, host:port or ray://host:port (default: "
                                               "start a local Ray)."),
    shard_index: int = typer.Option(0, help="Which part of a job split with --num-shards this run makes "
                                            "(e.g. $SLURM_ARRAY_TASK_ID)."),
    num_shards: int = typer.Option(1, help="Split the job into this many independent runs; `vimagen merge` "
                                           "joins their outputs."),
    unit_size: int = typer.Option(50, help="Episodes per shard (this decides the seeds, like --seed)."),
    oracle_style: str = typer.Option("vima", help="How the oracle shapes the recorded actions: vima (as "
                                                  "VIMA-Bench's oracle) or vimagen (our own routes); part of "
                                                  "the dataset's options, like --seed."),
    overwrite: bool = typer.Option(False, "--overwrite", metavar="",
                                   help="Replace an output made with other options."),
) -> None:
    """Run the oracle and record successful episodes as Parquet shards, in parallel and resumably."""
    from vimagen.generation.backends import make_backend
    from vimagen.generation.generate import run_job
    from vimagen.generation.job import SEED_STRIDE, GenerationError, Job
    from vimagen.generation.manifest import load_manifest
    from vimagen.generation.progress import make_progress
    from vimagen.recorder import GenerationConfig
    from vimagen.sim.tasks.base import check_oracle_style

    try:  # every option is checked before anything is written
        check_partition(partition)
        names = parse_tasks(tasks, partition)
        if n < 1:
            raise UsageError(f"--n must be at least 1 (got {n})")
        first = DEFAULT_SEED[partition] if seed is None else seed
        check_seed(first)
        job = Job(GenerationConfig(names, partition, n, first, oracle_style=check_oracle_style(oracle_style)),
                  unit_size, shard_index, num_shards)
        check_seed(first, max(u.first_seed - first for u in job.all_units()) + SEED_STRIDE - 1)
        check_out_path(out)
        check_writable_cache()
        runner = make_backend(backend, check_workers(workers), ray_address)
    except (UsageError, ValueError) as err:
        fail(str(err))
    display = make_progress(console, job)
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
    except KeyboardInterrupt as err:
        try:
            kept = load_manifest(out)
            what = f"with {plural(kept.episodes, 'episode')} in {len(kept.units)} of " \
                   f"{plural(kept.units_planned, 'shard')}"
        except (ValueError, OSError):
            what = "before the first shard"
        how = ("stopped by SIGTERM", 128 + signal.SIGTERM) if isinstance(err, Stopped) else ("interrupted", 130)
        fail(f"{how[0]} {what}; run the same command again to resume", code=how[1])
    tried = sum(r.seeds_tried for r in manifest.units.values())
    part = f" (shard {shard_index} of {num_shards}: `vimagen merge` joins them)" if num_shards > 1 else ""
    done = "was already complete: nothing to do" if already[0] else \
        f"this run took {time.perf_counter() - t0:.1f} s"
    console.print(f"{out} holds {plural(manifest.episodes, 'episode')} ({plural(manifest.actions, 'action')})"
                  f"{part}; {done}; oracle success {100 * manifest.episodes / max(tried, 1):.1f}%")


@app.command()
@one_line_errors()
def stats(dataset: Path = typer.Argument(..., help="A generated dataset directory.")) -> None:
    """Episodes and actions per task and partition, oracle successes and failures, sizes."""
    from converters.meta import is_conversion
    from vimagen.generation.stats import COLUMNS, dataset_stats, rows

    try:
        check_dataset_dir(dataset, "stats")
        if is_conversion(dataset):
            raise UsageError(f"{dataset} is a conversion (of `vimagen convert`), not a generated dataset; its "
                             f"meta.json has its counts; run `vimagen stats` on its source dataset")
        result = dataset_stats(dataset)
    except (UsageError, ValueError) as err:
        fail(str(err))
    if result.manifest is None and not result.groups:
        fail(f"{dataset} is not a dataset of `vimagen generate` (no manifest.json, no shards); give the --out "
             f"directory of a generate run")
    table = Table(title=str(dataset), box=box.SIMPLE_HEAD, pad_edge=False)
    for col in COLUMNS:
        table.add_column(col, justify="left" if col in ("task", "partition") else "right", no_wrap=True)
    for i, row in enumerate(rows(result)):
        table.add_row(*row, end_section=i == len(result.groups) - 1)
    console.print(table)
    m = result.manifest
    if m is not None:
        state = "complete" if m.complete else f"incomplete: {len(m.units)} of {m.units_planned} shards"
        console.print(f"{state}; made by: {m.command}", highlight=False, soft_wrap=True)
    for reason, count in result.total().reasons.most_common(5):
        console.print(f"  failure x{count}: {reason}", highlight=False)


@app.command()
@one_line_errors()
def validate(
    dataset: Path = typer.Argument(..., help="A generated (or converted) dataset directory."),
    replay: int = typer.Option(0, help="Also generate this many shards again from their seeds (spread over the "
                               "dataset; a large number means all) and compare their bytes: finds edited content "
                               "whose hashes were fixed up. A shard costs what generating it did."),
) -> None:
    """Check every shard (schema, images, T+1 observations, actions in the workspace) and the manifest."""
    from vimagen.generation.lock import is_busy
    from vimagen.generation.validate import validate as check
    from vimagen.quiet import silenced

    try:
        check_dataset_dir(dataset, "validate")
    except UsageError as err:
        fail(str(err))
    if is_busy(dataset):
        fail(f"{dataset} is being written by a running vimagen command (it holds the output's lock); validate "
             f"it once that run has ended", code=1)
    if replay < 0:
        fail(f"--replay must be >= 0 (got {replay}): the number of shards to generate again and compare")
    with silenced(2):  # libpng prints its own "libpng error:" lines; every problem is reported below
        problems = check(dataset, replay=replay)
    for problem in problems:
        err_console.print(problem, highlight=False, soft_wrap=True, markup=False)
    if problems:
        fail(f"{dataset}: {plural(len(problems), 'problem')}", code=1)
    console.print(f"{dataset}: valid")


@app.command()
@one_line_errors()
def merge(
    out: Path = typer.Argument(..., help="The merged dataset directory (absent, or an empty directory)."),
    inputs: list[Path] = typer.Argument(..., help="The outputs of every --shard-index of one command."),
) -> None:
    """Join the outputs of one job split with --shard-index/--num-shards into one dataset."""
    from vimagen.generation.merge import merge as join

    try:
        check_out_path(out, "OUT")
        check_apart(out, inputs, "OUT")
        manifest = join(out, inputs)
    except (UsageError, ValueError) as err:
        fail(str(err))
    console.print(f"merged {len(inputs)} outputs into {out}: {plural(manifest.episodes, 'episode')} in "
                  f"{plural(len(manifest.units), 'shard')}")


@app.command()
@one_line_errors(fix="choose another --out")
def show(
    dataset: Path = typer.Argument(..., help="A generated dataset directory or one shard."),
    episode: int = typer.Option(None, help="Index of the episode in shard order (default 0; or use --task/--seed)."),
    task: str = typer.Option(None, help="With --seed: draw the episode of this task ..."),
    seed: int = typer.Option(None, help="... and this seed (as in its episode id, e.g. rotate-train-0000003)."),
    partition: str = typer.Option(None, help="With --task/--seed: the partition, where the dataset holds several."),
    out: Path = typer.Option(Path("episode.png"), help="Where to write the contact sheet (.png or .jpg)."),
) -> None:
    """Draw one episode as a contact sheet: prompt, prompt assets, every observation, actions drawn on them
    (a legend on the sheet says the marks: red pick / sweep start, blue place / sweep end, rotations in degrees)."""
    from converters.meta import is_conversion
    from vimagen.dataset import DamagedShard, find_episode, load_episode
    from vimagen.quiet import silenced
    from vimagen.show import IMAGE_SUFFIXES, DamagedEpisode, contact_sheet, write_image

    try:
        if out.is_dir():
            raise UsageError(f"--out {out} is a directory; give a file name, e.g. --out {out / 'episode.png'}")
        if out.suffix.lower() not in IMAGE_SUFFIXES:
            raise UsageError(f"--out {out}: give a .png or .jpg name")
        check_out_path(out, directory=False)
        if is_conversion(dataset):
            raise UsageError(f"{dataset} is a conversion (of `vimagen convert`); `vimagen show` draws the episodes "
                             f"of its source dataset")
        if (task is None) != (seed is None):
            raise UsageError("--task and --seed go together: give both (or --episode K alone)")
        if task is not None and episode is not None:
            raise UsageError("give --episode K or --task T --seed S, not both")
        if partition is not None and task is None:
            raise UsageError("--partition applies with --task and --seed only")
        if partition is not None:
            check_partition(partition)
        episode = find_episode(dataset, task, seed, partition) if task is not None else (episode or 0)
        row = load_episode(dataset, episode)
        if "observations" not in row:
            raise UsageError(f"{dataset} holds no episodes (it is not a shard of `vimagen generate`)")
        with silenced(2):  # libpng's own "libpng error:" lines; a damaged image is reported below
            sheet = contact_sheet(row)
    except DamagedEpisode as err:
        fail(f"episode {row['episode_id']} (index {episode}) of {dataset} is damaged ({err}); run `vimagen validate` on the dataset and "
             f"regenerate the shard it names", code=1)
    except DamagedShard as err:
        fail(str(err), code=1)
    except (FileNotFoundError, IndexError, ValueError, UsageError) as err:
        fail(str(err))
    write_image(out, sheet)
    console.print(f"wrote {out} ({row['episode_id']}: {plural(len(row['actions']), 'action')})")


# Conversion commands live with the converters; their modules import nothing heavy until a command runs.
from converters.cli import convert as _convert  # noqa: E402
from converters.cli import export as _export  # noqa: E402

app.command("convert")(one_line_errors(resumable=True)(_convert))
app.command("export")(one_line_errors()(_export))

# Closed-loop evaluation commands live with the evaluation package.
from vimagen.evaluation.cli import compare_command as _compare  # noqa: E402
from vimagen.evaluation.cli import eval_command as _eval  # noqa: E402
from vimagen.evaluation.cli import first_actions_command as _first_actions  # noqa: E402
from vimagen.evaluation.cli import sweep_command as _sweep  # noqa: E402

app.command("eval")(one_line_errors(resumable=True)(_eval))
app.command("sweep")(one_line_errors(resumable=True)(_sweep))
app.command("compare-sweeps")(one_line_errors()(_compare))
app.command("first-actions")(one_line_errors()(_first_actions))

from vimagen.report.cli import report_command as _report  # noqa: E402

app.command("report")(one_line_errors()(_report))


def main() -> None:  # pragma: no cover
    app()


if __name__ == "__main__":  # pragma: no cover
    main()
