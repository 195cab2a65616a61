"""The live display of a generation: a bar per task and a total, with episodes/s, oracle success and time left."""
from __future__ import annotations

from collections import defaultdict

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, ProgressColumn, TextColumn, TimeRemainingColumn
from rich.text import Text

from vimagen.generation.generate import EpisodeDone, Job
from vimagen.generation.manifest import Manifest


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
        wanted: dict[str, int] = defaultdict(int)
        for unit in self.job.units():
            wanted[unit.task] += unit.count
        done: dict[str, int] = defaultdict(int)
        for rec in manifest.units.values():
            done[rec.task] += rec.episodes
        for task, total in wanted.items():
            self.bars[task] = self.progress.add_task(task, total=total, completed=done[task], tried=0, ok=0)
        self.bars["all"] = self.progress.add_task("all", total=sum(wanted.values()), completed=sum(done.values()),
                                                  tried=0, ok=0, rss="")

    def event(self, event) -> None:
        if not isinstance(event, EpisodeDone):
            return
        task = event.task
        self.tried[task] += 1
        self.ok[task] += event.success
        self.rss[event.worker] = event.rss
        advance = 1 if event.success else 0
        self.progress.update(self.bars[task], advance=advance, tried=self.tried[task], ok=self.ok[task])
        rss = f"{max(self.rss.values()) / 2 ** 20:.0f}MB" if any(self.rss.values()) else ""
        self.progress.update(self.bars["all"], advance=advance, tried=sum(self.tried.values()),
                             ok=sum(self.ok.values()), rss=rss)
