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
    "obj_det, obj_loc, act_pred, fut_pred; aux-d adds spa_rel, tmp_rel)."
)


def _fail(message: str) -> None:
    from vimagen.cli import fail

    fail(message)


def _exports(spec: str | None) -> list[str]:
    from .episodes import ConvertError
    from .export import EXPORTS

    names = [s.strip() for s in (spec or "").split(",") if s.strip()]
    for name in names:
        if name not in EXPORTS:
            raise ConvertError(f"unknown export {name!r}; choose from {', '.join(EXPORTS)}")
    return names


def convert(
    dataset: Path = typer.Argument(
        ..., help="A dataset directory made by `vimagen generate` (or one shard)."
    ),
    format: str = typer.Option(..., "--format", help=FORMAT_HELP),
    out: Path = typer.Option(
        ...,
        "--out",
        help="Output directory: new, or a conversion with the same options "
        "(missing shards are converted, others kept).",
    ),
    image_order: str = typer.Option(
        None, help="litevlp-m: collection (default: image tokens first) or interleaved."
    ),
    max_history: int = typer.Option(
        None, help="litevlp-m: at most this many earlier observations (default 4)."
    ),
    mix: bool = typer.Option(
        False,
        "--mix",
        help="aux-b/aux-d: add D-inBC and keep at most as many samples of "
        "each auxiliary set (LLaRA's 1:1 mix).",
    ),
    answer: str = typer.Option("multi", help="multi (all remaining actions, LLaRA's default) or single."),
    seed: int = typer.Option(0, help="Seed of the auxiliary questions' template draws and of the mix."),
    workers: int = typer.Option(min(2, os.cpu_count() or 1), help="Processes, one shard each at a time."),
    export: str = typer.Option(
        None, "--export", help="Also write OUT/llara and/or OUT/internvl (comma list: llara, internvl)."
    ),
    noise: str = typer.Option(
        None, "--noise", help="Main formats: detector noise, e.g. loc=0.5,drop=0.1 (loc, scale, drop, spurious, label)."
    ),
    noise_on: str = typer.Option(
        None, "--noise-on", help="Which descriptions --noise degrades: prompt, observations (default both)."
    ),
) -> None:
    """Convert recorded episodes to a conversation dataset (Parquet shards with Features + meta.json)."""
    from vimagen.cli import console

    from .convert import ConvertOptions, convert_dataset, write_meta
    from .episodes import ConvertError
    from .export import export_conversion

    t0 = time.perf_counter()
    try:
        targets = _exports(export)
        options = ConvertOptions(format, answer, image_order, max_history, mix, seed, noise, noise_on)
        meta = convert_dataset(dataset, out, options, workers=max(1, workers))
    except ConvertError as err:
        _fail(str(err))
    meta["command"] = " ".join(shlex.quote(a) for a in ["vimagen", *sys.argv[1:]])
    write_meta(out / "meta.json", meta)
    sets = ", ".join(f"{k} {v}" for k, v in meta["sets"].items())
    console.print(
        f"wrote {meta['samples']} samples ({sets}) from {meta['episodes']} episodes to {out} in "
        f"{time.perf_counter() - t0:.1f} s"
    )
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
    out: Path = typer.Option(..., "--out", help="Output directory (must not exist yet)."),
) -> None:
    """Write a dataset in another layout: VIMA's episode folders, LLaRA's JSON, InternVL's meta + JSONL."""
    from vimagen.cli import console

    from .episodes import ConvertError
    from .export import EXPORTS, export_conversion
    from .vima_export import export_vima

    t0 = time.perf_counter()
    try:
        if format == "vima":
            n, what = export_vima(dataset, out), "episodes"
        elif format in EXPORTS:
            n, what = export_conversion(dataset, out, format), "samples"
        else:
            raise ConvertError(f"unknown export format {format!r}; choose vima, llara or internvl")
    except ConvertError as err:
        _fail(str(err))
    console.print(f"exported {n} {what} to {out} ({format}) in {time.perf_counter() - t0:.1f} s")
