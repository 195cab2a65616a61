"""`vimagen report DIR --out SITE`: a static HTML report (pages and PNGs, no server, no network) of what another
command wrote.

One module per kind of input, each a reader into a typed view and a writer of its pages: `evaluation` (an eval
run), `sweep` (its levels are evaluations, reported inside it), `learning` (benchmarks/learn.py's work directory,
its two evaluations inside it) and `dataset` (a generated dataset). Shared by all: `site` (the output directory,
its marker, templates, atomic files) and `episode` (one episode's page, drawn by vimagen/show.py's code).
Templates, the stylesheet and the filter script are package data in `templates/`.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from vimagen.report.site import MARKER, ReportError

__all__ = ["MARKER", "Report", "ReportError", "input_kind", "write_report"]
KINDS = ("evaluation", "sweep", "learning run", "dataset")


@dataclass(frozen=True)
class Report:
    kind: str  # one of KINDS
    episodes: int  # episode pages the site holds
    written: int  # of which written by this call


def input_kind(path: Path) -> str:
    """What `path` is, one of KINDS. Raises ReportError naming what a report can be made of."""
    from converters.meta import is_conversion
    from vimagen.report.dataset import is_dataset
    from vimagen.report.evaluation import is_evaluation
    from vimagen.report.learning import is_learning_run
    from vimagen.report.sweep import is_sweep

    if not path.is_dir():
        raise ReportError(f"{path} {'is not a directory' if path.exists() else 'does not exist'}; give the --out "
                          "directory of vimagen eval, vimagen sweep or vimagen generate, or the --work directory of "
                          "benchmarks/learn.py")
    for kind, test in zip(KINDS, (is_evaluation, is_sweep, is_learning_run, is_dataset)):
        if test(path):
            return kind
    if is_conversion(path):
        raise ReportError(f"{path} is a conversion (of `vimagen convert`); report the dataset it was converted from")
    raise ReportError(f"{path} is not an evaluation (eval.json), a sweep (sweep.json), a learning run (report.json "
                      "of benchmarks/learn.py) or a generated dataset (manifest.json); give one of those")


def write_report(source: Path, out: Path, on_episode: Callable[[], None] | None = None) -> Report:
    """Read `source` and write (or finish) its report in `out`. Raises ReportError (one line) for an input that is
    not one of KINDS or an output that is not this report's."""
    from vimagen.generation.lock import locked
    from vimagen.report import dataset, evaluation, learning, sweep
    from vimagen.report.site import check_site, open_site

    source, out = Path(source), Path(out)
    kind = input_kind(source)
    if kind == "evaluation":
        view = evaluation.read_evaluation(source)
        pages = len(view.entries)
    elif kind == "sweep":
        view = sweep.read_sweep(source)
        pages = sum(len(c.entries) for c in view.cells.values())
    elif kind == "learning run":
        view = learning.read_learning(source)
        pages = sum(len(e.entries) for e in view.evals.values())
    else:
        view = dataset.read_dataset(source)
        pages = len(view.entries)
    check_site(out, source, kind)  # before anything is written
    out.mkdir(parents=True, exist_ok=True)
    title = f"{kind} {source.resolve().name}"
    try:
        with locked(out):
            site = open_site(out, source, kind)
            writer = {"evaluation": evaluation.write_evaluation, "sweep": sweep.write_sweep,
                      "learning run": learning.write_learning, "dataset": dataset.write_dataset}[kind]
            written = writer(site, view, title, on_episode=on_episode)
    except ReportError:
        raise
    except ValueError as err:  # another report is writing there (locked's one line)
        raise ReportError(str(err)) from None
    return Report(kind, pages, written)
