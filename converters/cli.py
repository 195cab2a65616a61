"""The `vimagen convert` and `vimagen export` commands (registered on the `vimagen` app in vimagen/cli.py)."""

from __future__ import annotations

import os
import shlex
import sys
import time
from pathlib import Path

import typer

FORMAT_HELP = (
    "d-inbc, inbc (LLaRA), litevlp-s, litevlp-m (LiteVLP), aux-b, aux-d (LLaRA's auxiliary sets: "
    "obj_det, obj_loc, act_pred, fut_pred; aux-d adds spa_rel, tmp_rel), scene-loc (vimagen's: a box read from "
    "the observations' detection text, no image)."
)


def _fail(message: str, code: int = 2) -> None:
    from vimagen.cliutil import fail

    fail(message, code)


def _exports(spec: str | None) -> list[str]:
    from vimagen.cliutil import comma_list

    from .episodes import ConvertError
    from .export import EXPORTS

    names = [] if spec is None else list(comma_list(spec, "--export"))
    for name in names:
        if name not in EXPORTS:
            raise ConvertError(f"unknown export {name!r}; choose from {', '.join(EXPORTS)}")
    return names


def _complete_source(dataset: Path, allow_partial: bool) -> None:
    """Refuse (ConvertError) a generated dataset that is incomplete or still being written, unless allowed."""
    from vimagen.dataset import open_source

    from .episodes import DatasetError

    try:
        open_source(dataset, allow_partial)
    except (FileNotFoundError, ValueError) as err:
        raise DatasetError(str(err)) from None


def convert(
    dataset: Path = typer.Argument(..., help="A dataset directory made by `vimagen generate` (or one shard)."),
    format: str = typer.Option(..., "--format", help=FORMAT_HELP),
    out: Path = typer.Option(
        ...,
        "--out",
        help="Output directory: new, or a conversion with the same options "
        "(missing shards are converted, others kept).",
    ),
    image_order: str = typer.Option(None, help="litevlp-m: collection (default: image tokens first) or interleaved."),
    max_history: int = typer.Option(None, help="litevlp-m: at most this many earlier observations (default 4)."),
    mix: bool = typer.Option(False, "--mix", help="aux-b/aux-d: add D-inBC and keep at most as many samples of "
                             "each auxiliary set (LLaRA's 1:1 mix)."),
    answer: str = typer.Option("multi", help="multi (all remaining actions, LLaRA's default) or single."),
    seed: int = typer.Option(0, help="Seed of the auxiliary questions' template draws and of the mix."),
    workers: int = typer.Option(min(2, os.cpu_count() or 1), help="Processes, one shard each at a time (at most "
                                                                    "one per core)."),
    export: str = typer.Option(
        None, "--export", help="Also write OUT/llara and/or OUT/internvl (comma list: llara, internvl)."
    ),
    allow_partial: bool = typer.Option(
        False,
        "--allow-partial",
        help="Convert a dataset that is incomplete or still being generated (its finished shards; "
        "recorded in meta.json).",
    ),
    noise: str = typer.Option(
        None, "--noise", help="Main formats: detector noise, e.g. loc=0.5,drop=0.1 (loc, scale, drop, spurious, label)."
    ),
    noise_on: str = typer.Option(
        None, "--noise-on", help="Which descriptions --noise degrades: prompt, observations (default both)."
    ),
    retry_samples: bool = typer.Option(
        False,
        "--retry-samples",
        help="Main formats: add, per suction action, the request after a missed pick (the miss in the history, "
        "the same observation), answered with that action (set <format>-retry).",
    ),
    retry_misses: int = typer.Option(
        None, "--retry-misses", help="With --retry-samples: one retry sample per count of misses 1 .. N (default 1)."
    ),
    retry_counts: str = typer.Option(
        None, "--retry-counts", help="With --retry-misses N: each (default: a sample per count 1 .. N) or one (one "
        "sample per action, its count drawn from 1 .. N)."
    ),
) -> None:
    """Convert recorded episodes to a conversation dataset (Parquet shards with Features + meta.json)."""
    if workers > 1:  # before the converters are imported here: the forkserver imports them meanwhile (pool.py)
        from .pool import pool_context

        pool_context(start=True)
    from vimagen.cliutil import UsageError, check_apart, check_out_path, check_seed, check_workers, console

    from .episodes import ConvertError

    t0 = time.perf_counter()
    try:  # every option is checked before anything is written
        targets = _exports(export)
        check_seed(seed)
        workers = check_workers(workers)
        check_out_path(out)
        check_apart(out, [dataset])
        options = _options(format, answer, image_order, max_history, mix, seed, noise, noise_on, retry_samples,
                           retry_misses, retry_counts)
    except (ConvertError, UsageError) as err:
        _fail(str(err))
    meta = _convert(dataset, out, options, workers, allow_partial, t0)
    sets = ", ".join(f"{k} {v}" for k, v in meta["sets"].items())
    console.print(
        f"wrote {meta['samples']} samples ({sets}) from {meta['episodes']} episodes to {out} in "
        f"{time.perf_counter() - t0:.1f} s"
    )
    _export_into(out, targets)


def _options(format: str, answer: str, image_order: str | None, max_history: int | None, mix: bool, seed: int,
             noise: str | None, noise_on: str | None, retry_samples: bool, retry_misses: int | None,
             retry_counts: str | None = None):
    """The conversion's options, checked, the noise parsed once here. Raises ConvertError."""
    from detectors import NoiseError, parse_noise

    from .convert import ConvertOptions
    from .episodes import ConvertError

    try:
        spec = parse_noise(noise, noise_on) if noise or noise_on else None
    except NoiseError as err:
        raise ConvertError(str(err)) from None
    options = ConvertOptions(format, answer, image_order, max_history, mix, seed, spec, retry_samples or None,
                             retry_misses, retry_counts)
    options.resolved()
    return options


def _convert(dataset: Path, out: Path, options, workers: int, allow_partial: bool, t0: float) -> dict:
    """Convert (or finish) the conversion, a plain line every few seconds; write its meta.json and card."""
    from vimagen.cliutil import console
    from vimagen.generation.progress import PLAIN_SECONDS

    from .card import write_card
    from .convert import convert_dataset, write_meta

    done = {"shards": 0, "samples": 0, "printed": time.perf_counter()}

    def progress(name: str, counts: dict) -> None:  # a line every few seconds: logs see the run move
        done["shards"] += 1
        done["samples"] += sum(counts.values())
        now = time.perf_counter()
        if now - done["printed"] >= PLAIN_SECONDS:
            done["printed"] = now
            console.print(f"converted {done['shards']} shards ({done['samples']} samples) in {now - t0:.0f} s; "
                          f"last {name}", highlight=False, soft_wrap=True)

    try:
        meta = convert_dataset(dataset, out, options, workers=workers, on_shard=progress, allow_partial=allow_partial)
    except ValueError as err:  # ConvertError, and the output's lock held by another run (as generate reports it)
        _fail(str(err))
    meta["command"] = " ".join(shlex.quote(a) for a in ["vimagen", *sys.argv[1:]])
    write_meta(out / "meta.json", meta)
    write_card(out, meta)
    return meta


def _export_into(out: Path, targets: list[str]) -> None:
    """`--export`: each export into the conversion, unless one is there (exports are complete or absent)."""
    from vimagen.cliutil import console

    from .episodes import ConvertError
    from .export import export_conversion

    for target in targets:
        dest = out / target
        if dest.exists():
            console.print(f"{dest} exists already (exports are complete or absent); kept")
            continue
        try:
            n = export_conversion(out, dest, target)
        except ConvertError as err:
            _fail(str(err))
        console.print(f"exported {n} samples to {dest} ({target})")


def export(
    dataset: Path = typer.Argument(
        ..., help="vima: a dataset of `vimagen generate`; llara, internvl: a conversion of `vimagen convert`."
    ),
    format: str = typer.Option(..., "--format", help="vima (VIMA's released layout), llara or internvl."),
    layout: str = typer.Option(
        "zip",
        help="vima only: zip (OUT/vima.zip as VIMA released it, what LLaRA's notebook reads), folders "
        "(its unpacked folders) or both.",
    ),
    out: Path = typer.Option(..., "--out", help="Output directory (must not exist yet)."),
    allow_partial: bool = typer.Option(
        False, "--allow-partial", help="vima: export a dataset that is incomplete or still being generated."
    ),
    relative: bool = typer.Option(
        False, "--relative", help="internvl: meta paths relative to the meta file, for an export you will move "
        "(default: absolute, so InternVL's scripts load it from any working directory)."
    ),
) -> None:
    """Write a dataset in another layout: VIMA's episode folders, LLaRA's JSON, InternVL's meta + JSONL."""
    from vimagen.cliutil import UsageError, check_apart, check_out_path, console
    from vimagen.generation.stats import human_bytes
    from vimagen.quiet import silenced

    from .episodes import ConvertError
    from .export import EXPORTS, export_conversion
    from .vima_export import LAYOUTS, export_vima

    t0 = time.perf_counter()
    try:
        if format not in ("vima", *EXPORTS):
            raise ConvertError(f"unknown export format {format!r}; choose vima, llara or internvl")
        if layout not in LAYOUTS:
            raise ConvertError(f"unknown --layout {layout!r}; choose one of {', '.join(LAYOUTS)}")
        if format != "vima" and layout != "zip":
            raise ConvertError("--layout applies to --format vima only")
        if relative and format != "internvl":
            raise ConvertError("--relative applies to --format internvl only")
        check_out_path(out)
        check_apart(out, [dataset])
        if out.exists():
            raise ConvertError(f"export target {out} already exists; choose another --out or remove it")
        if format == "vima":
            _complete_source(dataset, allow_partial)
            with silenced(2):  # libpng's own lines for a damaged image; the error below names the shard
                n, what = export_vima(dataset, out, layout), "episodes"
        else:
            n, what = export_conversion(dataset, out, format, relative), "samples"
    except (ConvertError, UsageError) as err:
        _fail(str(err))
    size = sum(p.stat().st_size for p in out.rglob("*") if p.is_file())
    console.print(
        f"exported {n} {what} to {out} ({format}{', ' + layout if format == 'vima' else ''}; "
        f"{human_bytes(size)}) in {time.perf_counter() - t0:.1f} s"
    )
