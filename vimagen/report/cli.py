"""The `vimagen report` command (registered on the `vimagen` app in vimagen/cli.py); imports nothing heavy until
it runs, so `vimagen --help` stays fast."""
from __future__ import annotations

import time
from pathlib import Path

import typer


def report_command(
    source: Path = typer.Argument(..., help="What to report: the --out of vimagen eval, vimagen sweep or vimagen "
                                            "generate, or the --work of benchmarks/learn.py."),
    out: Path = typer.Option(..., help="The site's directory: new, or this report's (the same command again "
                                       "finishes it and writes only the pages that are missing)."),
) -> None:
    """Write a static HTML report (pages and PNGs; open OUT/index.html from disk): per-task success with Wilson
    intervals, every episode filterable by task, partition and outcome, a page per episode with the action drawn
    on each observation and the answer as written; a sweep's plot and table; a learning run's curves."""
    from vimagen.cliutil import UsageError, check_out_path, console, fail, plural
    from vimagen.generation.progress import PLAIN_SECONDS
    from vimagen.report import ReportError, write_report
    from vimagen.report.site import DamagedInput

    t0 = last = time.perf_counter()
    count = [0]

    def progress() -> None:
        nonlocal last
        count[0] += 1
        if time.perf_counter() - last >= PLAIN_SECONDS:
            last = time.perf_counter()
            console.print(f"{plural(count[0], 'episode page')} written ({count[0] / (last - t0):.0f}/s)")

    try:
        check_out_path(out)
        done = write_report(source, out, on_episode=progress)
    except DamagedInput as err:
        fail(str(err), code=1)
    except (UsageError, ReportError) as err:
        fail(str(err))
    seconds = time.perf_counter() - t0
    console.print(f"wrote {out / 'index.html'}: the report of the {done.kind} {source} "
                  f"({plural(done.episodes, 'episode page')}, {done.written} written now) in {seconds:.1f} s")
