"""MOC on our data: the image-token reduction per task and overall, and what it saves in a training step.

    python benchmarks/moc.py --data DIR [--scope all|observations] [--limit N] [--steps 5] [--batch 8]

DIR is a litevlp-m conversion (`vimagen convert DATASET --format litevlp-m --out DIR`). The reduction uses
InternVL's preprocessing (one 448-pixel tile per image, 28-pixel blocks, 256 tokens per image), the same code as
training (`litevlp_train.stats`). The step time is a tiny random InternVL (vision hidden 64, 2 layers, but 448-pixel
tiles so that each image is 256 tokens as in the full model; Qwen2 hidden 64, 2 layers) trained on one batch of
multi-image samples (from as many tasks as the batch holds) on this CPU, forward + backward + AdamW, with MOC and
without, in the same run; medians.
LiteVLP reports about 60 % fewer image tokens and 47.5 % less training time (full model, GPUs).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path


def step_times(model, batch, steps: int) -> list[float]:
    import torch

    optimizer = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=1e-5)
    times = []
    for _ in range(steps + 1):  # the first step warms up
        t0 = time.perf_counter()
        model(**batch).loss.backward()
        optimizer.step()
        optimizer.zero_grad(set_to_none=True)
        times.append(time.perf_counter() - t0)
    return times[1:]


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", required=True, type=Path, help="A litevlp-m conversion.")
    parser.add_argument("--scope", default="all", choices=["all", "observations"])
    parser.add_argument("--eps", type=float, default=1e-5)
    parser.add_argument("--limit", type=int, default=None, help="Count the first N samples only.")
    parser.add_argument("--steps", type=int, default=5, help="Timed training steps per variant.")
    parser.add_argument("--batch", type=int, default=8, help="Samples per training step.")
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's).")
    args = parser.parse_args(argv)

    import torch
    from rich.console import Console

    from litevlp_train import moc
    from litevlp_train.data import (
        ChatEncoder,
        ConversationDataset,
        DataError,
        load_sets,
        make_collator,
        spread_over_tasks,
    )
    from litevlp_train.model import freeze_vision, load_model
    from litevlp_train.stats import moc_stats, stats_table
    from litevlp_train.tiny import make_tiny

    if args.threads:
        torch.set_num_threads(args.threads)
    console = Console(width=120)
    config = moc.MOCConfig(True, args.eps, args.scope)
    t0 = time.perf_counter()
    try:
        stats = moc_stats([args.data], config, limit=args.limit)
    except DataError as err:
        sys.exit(f"error: {err}")
    console.print(stats_table(stats, f"MOC image tokens (scope {args.scope}, eps {args.eps:g}, 448-px tiles)"))
    console.print(
        f"overall: {stats.total.image_tokens} image tokens, {stats.total.kept} kept, "
        f"reduction {stats.total.reduction:.1%} over {stats.total.samples} samples "
        f"({time.perf_counter() - t0:.1f} s)"
    )

    with tempfile.TemporaryDirectory(prefix="moc-bench-") as tmp:
        ckpt = make_tiny(Path(tmp) / "tiny448", data=args.data, image_size=448)
        encoder = ChatEncoder.from_pretrained(ckpt)
        rows = load_sets([args.data], cache_dir=str(Path(tmp) / "cache"))
        picks = spread_over_tasks(rows, args.batch)
        dataset = ConversationDataset(rows, encoder)
        features = [dataset[i] for i in picks]
        results = {}
        for name, cfg in (("MOC", config), ("no MOC", moc.MOCConfig(enabled=False))):
            torch.manual_seed(0)
            model = load_model(ckpt).train()
            freeze_vision(model)
            batch = make_collator(model, encoder, cfg)(features)
            times = step_times(model, batch, args.steps)
            kept = int(batch["moc_keep"].sum())
            results[name] = (statistics.median(times), batch["input_ids"].shape, kept, batch["moc_keep"].numel())
        for name, (median, shape, kept, total) in results.items():
            console.print(
                f"tiny model, CPU, {name:6}: batch {tuple(shape)} ({kept}/{total} image tokens), "
                f"median step {median * 1000:.0f} ms over {args.steps} steps"
            )
        ratio = results["MOC"][0] / results["no MOC"][0]
        console.print(f"step time with MOC / without: {ratio:.2f} ({1 - ratio:.1%} less), same run, same batch")


if __name__ == "__main__":
    main()
