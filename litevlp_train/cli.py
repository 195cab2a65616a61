"""`litevlp-train`: train, make-model (make-tiny: its smallest preset), merge, export-serving, moc-stats,
convert-internvl2."""

from __future__ import annotations

import math
from pathlib import Path

import typer
from rich.console import Console

from vimagen.cliutil import UsageError, fail, one_line_errors

from .constants import BLOCK, DEFAULT_EPS, check_tile_size

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                  rich_markup_mode=None,  # plain help, as `vimagen` prints it
                  help="LiteVLP fine-tuning on vimagen's converted sets.")
console = Console(stderr=True, soft_wrap=True)  # one-line errors stay one line


# A mistake in the command's input: one line and exit code 2, as `vimagen` reports it (OSError, SIGTERM and Ctrl-C
# are one_line_errors'). DataError and ModelError are ValueErrors; naming them would import torch.
BAD_INPUT = (UsageError, ValueError, FileExistsError, FileNotFoundError)


@app.command(context_settings={"allow_extra_args": True, "ignore_unknown_options": True}, add_help_option=False)
@one_line_errors(resumable=True)
def train(ctx: typer.Context):
    """Fine-tune (LiteVLP's recipe by default): --data SET... --model CHECKPOINT --out OUT, then any transformers
    TrainingArguments (--num_train_epochs 1 --per_device_train_batch_size 4 --bf16 True ...); --help lists them."""
    from .arguments import help_text, parse

    if {"-h", "--help"} & set(ctx.args):
        return typer.echo(help_text())
    from .outputs import claim_output, finish_output
    from .train import train as run

    try:
        args = parse(ctx.args)
        # its own inputs, others' files, other options
        output = claim_output(args.model, args.data, args.training, args.eval.fit_schedule_to_budget)
        if output.complete:
            return console.print(f"{output.path} already holds the final model of this run; nothing to do")
        final = run(*args)
        finish_output(output)
    except BAD_INPUT as err:
        fail(str(err))
    console.print(f"final model in {final}")


@app.command("make-model")
@one_line_errors()
def make_model(
    out: Path = typer.Argument(..., help="New directory for the checkpoint."),
    preset: str = typer.Option("tiny", help="Starting size: tiny, small, base or large; the options below override it."),
    hidden: int = typer.Option(None, help="Width of the ViT and the LLM."),
    layers: int = typer.Option(None, help="Layers of the ViT and of the LLM."),
    heads: int = typer.Option(None, help="Attention heads (1 or even; the LLM's KV heads are half)."),
    image_size: int = typer.Option(None, help="Tile size in pixels (a multiple of 28; (S/28)^2 image tokens a tile)."),
    vocab_size: int = typer.Option(None, help="Tokenizer vocabulary size."),
    vision_hidden: int = typer.Option(None, help="ViT width, when not the LLM's."),
    vision_layers: int = typer.Option(None, help="ViT layers, when not the LLM's."),
    downsample_ratio: float = typer.Option(None, help="Pixel shuffle: 0.5 (InternVL's: a token per 28x28 pixels) or "
                                           "1.0 (a token per 14x14 patch: 4x the image tokens, same ViT)."),
    vocab_from: list[Path] = typer.Option(None, help="Converted set(s) whose texts train the tokenizer (shorter "
                                          "sequences); repeat for several."),
    seed: int = typer.Option(0, help="Seed of the random weights."),
    tokenizer: str = typer.Option(None, help="words (a word is one token wherever it stands; LLaRA's tags and "
                                  "action formats are one token) or phrases (merges cross spaces). Default: phrases "
                                  "with --vocab-from, words without."),
):
    """Write a random InternVL-architecture checkpoint of the size you choose, with a tokenizer trained on the data."""
    from dataclasses import replace

    from .presets import PRESETS
    from .tiny import make_model as make

    if preset not in PRESETS:
        fail(f"unknown --preset {preset!r}; choose one of {', '.join(PRESETS)}")
    given = dict(hidden=hidden, layers=layers, heads=heads, image_size=image_size, vocab_size=vocab_size,
                 vision_hidden=vision_hidden, vision_layers=vision_layers, downsample_ratio=downsample_ratio)
    size = replace(PRESETS[preset], **{k: v for k, v in given.items() if v is not None})
    try:
        path = make(out, size, vocab_from or None, seed, tokenizer)
    except BAD_INPUT as err:
        fail(str(err))
    console.print(f"{_parameters(path)} parameters ({size.hidden} wide, {size.layers} layers, {size.heads} heads, "
                  f"{size.image_size}-px tiles) in {path}")


@app.command("make-tiny")
@one_line_errors()
def make_tiny(
    out: Path = typer.Argument(..., help="New directory for the checkpoint."),
    data: Path = typer.Option(None, help="A converted set whose texts train the tokenizer (shorter sequences)."),
    seed: int = typer.Option(0, help="Seed of the random weights."),
    image_size: int = typer.Option(56, help="Tile size in pixels (a multiple of 28)."),
):
    """Write a tiny random InternVL checkpoint (tests, smoke runs): `make-model --preset tiny`."""
    from .tiny import make_tiny as make

    try:  # the size is checked before anything is written
        console.print(f"tiny checkpoint in {make(out, data, seed, image_size)}")
    except BAD_INPUT as err:
        fail(str(err))


def _parameters(path: Path) -> str:
    from safetensors import safe_open

    total = 0
    for shard in path.glob("*.safetensors"):
        with safe_open(shard, "pt") as f:
            total += sum(math.prod(f.get_slice(k).get_shape()) for k in f.keys())
    return f"{total / 1e6:.1f} M"


@app.command("moc-stats")
@one_line_errors()
def moc_stats(
    data: list[Path] = typer.Option(..., "--data", help="A converted set; repeat for several."),
    eps: float = typer.Option(DEFAULT_EPS, help="Static-block threshold on the normalised pixels."),
    scope: str = typer.Option("all", help="all (goal images take part) or observations."),
    image_size: int = typer.Option(448, help="Tile size (InternVL: 448)."),
    max_tiles: int = typer.Option(1, help="Tiles per image (1: one 448 tile)."),
    limit: int = typer.Option(None, help="Only the first N samples."),
    model: Path = typer.Option(None, "--model", help="A checkpoint: count with its image processor, tile size "
                               "and block, as its training does (then --image-size is ignored)."),
):
    """Print the image tokens MOC keeps and drops, per task and overall."""
    from . import moc
    from .stats import checkpoint_geometry, stats_table
    from .stats import moc_stats as count

    if limit is not None and limit < 1:
        fail(f"--limit must be at least 1 (got {limit})")
    if max_tiles < 1:
        fail(f"--max-tiles must be at least 1 (got {max_tiles})")
    if not eps >= 0:
        fail(f"--eps must be >= 0 (got {eps})")
    try:
        check_tile_size(image_size)
        processor, block = None, BLOCK
        if model is not None:
            processor, image_size, block = checkpoint_geometry(model)
        stats = count(data, moc.MOCConfig(True, eps, scope), image_size, block, max_tiles, processor, limit)
        if processor is None:
            from .processor import image_processor

            processor = image_processor(image_size)
    except BAD_INPUT as err:
        fail(str(err))
    Console(width=120).print(stats_table(stats))
    console.print(f"image processor {type(processor).__name__}, {image_size}-pixel tiles, {block}-pixel blocks"
                  + ("" if model is not None else " (give --model CK to count as that checkpoint's training does)"))


@app.command("convert-internvl2")
@one_line_errors()
def convert_internvl2(
    source: Path = typer.Argument(..., help="An original InternVL2 checkpoint (remote-code layout)."),
    out: Path = typer.Argument(..., help="New directory for the native (-hf layout) checkpoint."),
):
    """Map an original InternVL2 checkpoint (vision_model, mlp1, language_model) to the native layout."""
    from .convert_internvl2 import convert

    try:
        console.print(f"native checkpoint in {convert(source, out)}")
    except BAD_INPUT as err:
        fail(str(err))


@app.command()
@one_line_errors()
def merge(
    lora: Path = typer.Argument(..., help="A LoRA run's directory (its final OUT or a checkpoint-N)."),
    out: Path = typer.Argument(..., help="New directory for the merged native checkpoint."),
    base: Path = typer.Option(None, help="The base model (default: the one adapter_config.json names)."),
):
    """Fold a LoRA run's adapters into its base model: a plain native checkpoint (`litevlp:OUT`, export-serving)."""
    from .lora import merge as run

    try:
        console.print(f"merged checkpoint in {run(lora, out, base)}")
    except BAD_INPUT as err:
        fail(str(err))


@app.command("export-serving")
@one_line_errors()
def export_serving(
    checkpoint: Path = typer.Argument(..., help="A trained checkpoint (`litevlp-train train` OUT, or merged LoRA)."),
    out: Path = typer.Argument(..., help="New directory for the plain InternVL checkpoint."),
    drop_moc: bool = typer.Option(False, "--drop-moc", help="Export a MOC-trained checkpoint anyway, MOC dropped "
                                  "(served, it sees every image token and no run lengths; refused without this)."),
):
    """Write a plain InternVLForConditionalGeneration checkpoint (MOC off, tiling as trained) for vLLM and
    `vimagen eval --policy openai:URL` or `transformers:OUT`."""
    from .export import export_serving as run

    try:
        path = run(checkpoint, out, drop_moc)
    except BAD_INPUT as err:
        fail(str(err))
    import json

    from .export import Serving

    serving = Serving.read(path)
    console.print(f"serving checkpoint in {path} (MOC off: every image token kept); vLLM: --mm-processor-kwargs "
                  f"'{json.dumps(serving.mm_processor_kwargs)}' ({serving.tokens_per_image} tokens "
                  "per image at most)")


def main():
    app()


if __name__ == "__main__":
    main()
