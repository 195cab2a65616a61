"""The site a report writes, shared by every kind of input: its output directory and what may be written there.

The directory is new (absent or empty) or a report of the same input, which `MARKER` records: a directory holding
files this command did not write, or the report of another input, is refused. Every file is written through
vimagen/writers.py (complete or absent); pages are rendered from the package's jinja2 templates with autoescape,
so the text of a policy's answer reaches the page exactly as written; the stylesheet and the filter script are
copied once, so the site needs no network and opens from disk.
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from vimagen import __version__
from vimagen.recorder import encode_png
from vimagen.writers import TEMP_NAME, write_bytes_atomic, write_json_atomic, write_text_atomic

MARKER = "vimagen-report.json"  # what says the directory is a report, and of which input
STATIC = ("report.css", "filter.js")  # package files every page links to, under static/


class ReportError(ValueError):
    """An input that is not a report's, or an output that is not ours: one line."""


class DamagedInput(ReportError):
    """An input whose shard or image does not read (exit 1, as `vimagen show` reports a damaged episode)."""


def _templates():
    import jinja2

    return jinja2.Environment(loader=jinja2.PackageLoader("vimagen.report", "templates"),
                              autoescape=True, trim_blocks=True, lstrip_blocks=True,
                              undefined=jinja2.StrictUndefined)


@dataclass
class Site:
    """The report's directory (`root`), and `base`: the folder of it this part writes (a sweep's cell, a learning
    run's evaluation), so one input's report can sit inside another's."""

    root: Path
    base: str = ""
    env: object = None  # the jinja2 Environment of the package's templates

    def path(self, rel: str) -> Path:
        return self.root / self.base / rel

    def part(self, folder: str) -> Site:
        """The site of a report inside this one, in `folder`."""
        return Site(self.root, f"{self.base}{folder}/", self.env)

    def up(self, rel: str) -> str:
        """The relative way from page `rel` back to the site's root ("" or "../" repeated)."""
        return "../" * (self.base + rel).count("/")

    def page(self, rel: str, template: str, **context) -> None:
        """Render `template` into page `rel` (relative to this part)."""
        text = self.env.get_template(template).render(static=self.up(rel) + "static/", version=__version__,
                                                      **context)
        write_text_atomic(self.path(rel), text)

    def png(self, rel: str, rgb: np.ndarray) -> None:
        self.write(rel, encode_png(rgb))  # the recorder's PNG settings

    def write(self, rel: str, data: bytes) -> None:
        write_bytes_atomic(self.path(rel), data)

    def exists(self, rel: str) -> bool:
        return self.path(rel).is_file()


def _marker(source: Path, kind: str) -> dict:
    return {"kind": "vimagen report", "input": kind, "source": str(Path(source).resolve())}


def check_site(out: Path, source: Path, kind: str) -> None:
    """Refuse an output that is a file, lies inside the input or holds it, holds files a report did not write, or
    holds the report of another input (ReportError, one line)."""
    from vimagen.cliutil import UsageError, check_apart

    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ReportError(f"--out {out} is a file; give a directory")
    try:
        check_apart(out, [source])
    except UsageError as err:
        raise ReportError(str(err)) from None
    if not out.is_dir() or not any(out.iterdir()):
        return
    try:
        old = json.loads((out / MARKER).read_text())
    except (OSError, ValueError):
        old = None
    if not isinstance(old, dict) or old.get("kind") != "vimagen report":
        raise ReportError(f"--out {out} holds files that vimagen report did not write; choose another --out")
    if (old.get("input"), old.get("source")) != (kind, _marker(source, kind)["source"]):
        raise ReportError(f"--out {out} holds the report of the {old.get('input')} {old.get('source')}; choose "
                          "another --out, or remove it")


def open_site(out: Path, source: Path, kind: str) -> Site:
    """The site at `out` for the report of `source` (a `kind` of input), new or resumed (check_site's refusals
    first, then what a killed report left is removed); the marker and the static files are written."""
    out = Path(out)
    check_site(out, source, kind)
    _remove_temporaries(out)
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / MARKER, _marker(source, kind))
    site = Site(out, env=_templates())
    for name in STATIC:
        write_text_atomic(site.path(f"static/{name}"),
                          resources.files("vimagen.report").joinpath("templates", name).read_text())
    return site


def _remove_temporaries(out: Path) -> None:
    """What a killed report left: its own temporary files and folders (writers.temp_name), nothing else."""
    import shutil

    for folder, dirs, files in os.walk(out):
        for name in [*files, *dirs]:
            if TEMP_NAME.fullmatch(name):
                path = Path(folder) / name
                shutil.rmtree(path) if path.is_dir() and not path.is_symlink() else path.unlink()
        dirs[:] = [d for d in dirs if not TEMP_NAME.fullmatch(d)]
