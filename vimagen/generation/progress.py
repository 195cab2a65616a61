"""The display of a generation: live bars on a terminal, plain lines in a log file (SLURM, nohup, a pipe).

On a terminal: a bar per task and a total, with episodes/s, oracle success and time left; a task's rate counts
from its own first episode (tasks start one after another when there are fewer workers than tasks). Elsewhere
rich's live display would stay silent until the end, so a line is printed every `PLAIN_SECONDS` instead:
episodes done of planned, episodes/s, time left, failures; and a line per task at the end.
"""
from __future__ import annotations

import time
from collections import defaultdict

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, ProgressColumn, TextColumn, TimeRemainingColumn
from rich.text import Text

from vimagen.generation.job import EpisodeDone, Job
from vimagen.generation.manifest import Manifest

PLAIN_SECONDS = 5.0  # between two progress lines in a log


def make_progress(console: Console, job: Job):
    """The display that fits where the console writes: GenerationProgress or PlainProgress."""
    return GenerationProgress(console, job) if console.is_terminal else PlainProgress(console, job)


def _wanted(job: Job, manifest: Manifest) -> tuple[dict[str, int], dict[str, int]]:
    """Episodes planned and already recorded, per task."""
    wanted: dict[str, int] = defaultdict(int)
    for unit in job.units():
        wanted[unit.task] += unit.count
    done: dict[str, int] = defaultdict(int)
    for rec in manifest.units.values():
        done[rec.task] += rec.episodes
    return wanted, done


def duration(seconds: float) -> str:
    seconds = int(round(seconds))
    h, rest = divmod(seconds, 3600)
    return f"{h}:{rest // 60:02d}:{rest % 60:02d}"


class _RateColumn(ProgressColumn):
    """Episodes per second and oracle success over this run (resumed episodes not counted), workers' memory."""

    def render(self, task) -> Text:
        tried, ok = task.fields.get("tried", 0), task.fields.get("ok", 0)
        elapsed = task.finished_time if task.finished else task.elapsed
        rate = f"{ok / elapsed:5.1f} ep/s" if ok and elapsed else "  -  ep/s"
        success = f"{100 * ok / tried:3.0f}% ok" if tried else "  - ok"
        rss = task.fields.get("rss", "")
        return Text(f"{rate} {success}{' ' + rss if rss else ''}", no_wrap=True)


class GenerationProgress:
    """Give run_job `start` (the display appears once the output is accepted) and `event`; `stop` at the end."""

    def __init__(self, console: Console, job: Job):
        self.job = job
        self.progress = Progress(TextColumn("[bold]{task.description}"), BarColumn(bar_width=16),
                                 MofNCompleteColumn(), _RateColumn(), TimeRemainingColumn(), console=console,
                                 transient=False,
                                 refresh_per_second=4)
        self.bars: dict[str, int] = {}
        self.tried: dict[str, int] = defaultdict(int)
        self.ok: dict[str, int] = defaultdict(int)
        self.rss: dict[int, int] = {}

    def stop(self) -> None:
        if self.bars:
            self.progress.stop()

    def start(self, manifest: Manifest) -> None:
        self.progress.start()
        wanted, done = _wanted(self.job, manifest)
        for task, total in wanted.items():  # a task's clock starts at its first episode (see event)
            self.bars[task] = self.progress.add_task(task, total=total, completed=done[task], tried=0, ok=0,
                                                     start=False)
        self.bars["all"] = self.progress.add_task("all", total=sum(wanted.values()), completed=sum(done.values()),
                                                  tried=0, ok=0, rss="")

    def event(self, event) -> None:
        if not isinstance(event, EpisodeDone):
            return
        task = event.task
        if not self.tried[task]:
            self.progress.start_task(self.bars[task])
        self.tried[task] += 1
        self.ok[task] += event.success
        self.rss[event.worker] = event.rss
        advance = 1 if event.success else 0
        self.progress.update(self.bars[task], advance=advance, tried=self.tried[task], ok=self.ok[task])
        rss = f"worker memory {max(self.rss.values()) / 2 ** 20:.0f}MB" if any(self.rss.values()) else ""
        self.progress.update(self.bars["all"], advance=advance, tried=sum(self.tried.values()),
                             ok=sum(self.ok.values()), rss=rss)


class PlainProgress:
    """Progress for a log: one line every `every` seconds, and one line per task at the end."""

    def __init__(self, console: Console, job: Job, every: float | None = None):
        self.console = console
        self.job = job
        self.every = PLAIN_SECONDS if every is None else every
        self.wanted: dict[str, int] = {}
        self.done: dict[str, int] = {}
        self.tried: dict[str, int] = defaultdict(int)
        self.ok: dict[str, int] = defaultdict(int)
        self.first: dict[str, float] = {}  # each task's first episode of this run
        self.last: dict[str, float] = {}
        self.t0 = self.printed = 0.0

    def start(self, manifest: Manifest) -> None:
        wanted, done = _wanted(self.job, manifest)
        self.wanted, self.done = dict(wanted), {t: done[t] for t in wanted}
        self.t0 = self.printed = time.perf_counter()
        left = sum(self.wanted.values()) - sum(self.done.values())
        self._print(f"generating {left} of {sum(self.wanted.values())} episodes "
                    f"({len(self.wanted)} tasks; {sum(self.done.values())} already recorded)")

    def event(self, event) -> None:
        if not isinstance(event, EpisodeDone):
            return
        now = time.perf_counter()
        self.first.setdefault(event.task, now)
        self.last[event.task] = now
        self.tried[event.task] += 1
        self.ok[event.task] += event.success
        self.done[event.task] = self.done.get(event.task, 0) + event.success
        if now - self.printed >= self.every:
            self.printed = now
            self._print(self.line(now))

    def line(self, now: float) -> str:
        total, done = sum(self.wanted.values()), sum(self.done.values())
        ok, tried = sum(self.ok.values()), sum(self.tried.values())
        elapsed = now - self.t0
        rate = ok / elapsed if elapsed > 0 else 0.0
        eta = duration((total - done) / rate) if rate > 0 else "-"
        return (f"{done}/{total} episodes ({100 * done / max(total, 1):.0f}%), {rate:.2f} ep/s, ETA {eta}, "
                f"{tried - ok} failed seeds, {duration(elapsed)} elapsed")

    def stop(self) -> None:
        if not self.wanted or not self.tried:
            return
        self._print(self.line(time.perf_counter()))
        for task in self.wanted:
            if not self.tried[task]:
                continue
            seconds = self.last[task] - self.first[task]
            # from the task's first to its last episode: n episodes span n - 1 gaps
            rate = f"{(self.ok[task] - 1) / seconds:.2f} ep/s" if seconds > 0 and self.ok[task] > 1 else "- ep/s"
            self._print(f"  {task}: {self.done[task]}/{self.wanted[task]} episodes, {rate}, "
                        f"{100 * self.ok[task] / self.tried[task]:.0f}% oracle success")

    def _print(self, text: str) -> None:
        self.console.print(text, highlight=False, markup=False, soft_wrap=True)
        self.console.file.flush()
