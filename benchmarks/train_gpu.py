"""Full-size training step: InternVL2-1B's architecture from its config (random weights), one batch of real
litevlp-m samples spread over tasks, with MOC and without in the same process: step time, tokens/s, the split
between ViT (+ projector), LLM (forward + backward) and optimizer, and peak memory.

    python benchmarks/train_gpu.py --data DIR [--batch 4] [--steps 10] [--rounds 2] [--attn sdpa]
                                   [--no-bf16] [--gradient-checkpointing]
    python benchmarks/train_gpu.py --data DIR --tiny      # the CPU smoke path (tiny layers, full-size images)

The architecture is InternVL2-1B's: InternViT-300M (448 px, patch 14, 24 layers, hidden 1024, qkv bias) +
pixel shuffle 0.5 + MLP projector + Qwen2-0.5B (hidden 896, 24 layers, 14 heads, 2 KV heads, vocab 151655,
untied embeddings); ViT frozen as in LiteVLP. No weights are needed: the point is time and memory. The text goes
through a tokenizer trained offline on the set (ids fit the 151655 vocabulary), so sequence lengths are close to,
not equal to, those of the real Qwen2 tokenizer. The batch takes multi-image samples from every task in turn (as
benchmarks/moc.py does), not the first rows of one task. On a GPU the step is bf16 autocast over float32 master
weights (what `Trainer --bf16` does), AdamW; memory is torch.cuda.max_memory_allocated per variant. The variants
alternate in `--rounds` rounds of `--steps` timed steps each (after one warm-up step per round) and the figures
are medians over all their timed steps, so a drift of the machine reaches both alike.

`--tiny` keeps InternVL's 448-pixel tiles and 28-pixel blocks (256 tokens per image, the same MOC plan and the
same sequence lengths as the full model) but 2 layers of hidden 64 on both sides: on CPU it gives a meaningful
MOC/no-MOC ratio of sequence length and step time. On CPU the peak is the process's maximum resident set
(ru_maxrss), which also counts what the variant before left, so it is printed but its ratio is not meaningful.
"""

from __future__ import annotations

import argparse
import contextlib
import resource
import statistics
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path


def internvl2_1b_config(tokenizer):
    from transformers import InternVLConfig

    return InternVLConfig(
        vision_config=dict(  # noqa: C408 - the config's own keyword names
            hidden_size=1024, num_hidden_layers=24, num_attention_heads=16, intermediate_size=4096,
            image_size=448, patch_size=14, attention_bias=True, norm_type="layer_norm", layer_norm_eps=1e-6,
        ),
        text_config=dict(  # noqa: C408
            model_type="qwen2", hidden_size=896, num_hidden_layers=24, num_attention_heads=14,
            num_key_value_heads=2, intermediate_size=4864, vocab_size=151655, max_position_embeddings=32768,
            rope_theta=1000000.0, rms_norm_eps=1e-6, tie_word_embeddings=False,
        ),
        image_token_id=tokenizer.context_image_token_id,
        image_seq_length=256,
        downsample_ratio=0.5,
        tie_word_embeddings=False,
    )


@dataclass
class Variant:
    """The timed steps of one variant (seconds per phase, one entry per step) and what its batch holds."""

    name: str
    batch: dict
    tokens: int  # real (unpadded) tokens the LLM sees per step
    vit: list[float] = field(default_factory=list)
    llm: list[float] = field(default_factory=list)
    optimizer: list[float] = field(default_factory=list)
    peak: int = 0

    @property
    def step(self) -> float:
        return statistics.median(a + b + c for a, b, c in zip(self.vit, self.llm, self.optimizer))


def peak_bytes(device) -> int:
    import torch

    if device.type == "cuda":
        return torch.cuda.max_memory_allocated(device)
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def run_round(model, variant: Variant, steps: int, device, bf16: bool) -> None:
    """One warm-up step and `steps` timed ones, each split into ViT + projector (with MOC's compression), LLM
    forward + backward, optimizer."""
    import torch

    optimizer = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=2e-5, weight_decay=0.01)
    batch = {k: v.to(device) for k, v in variant.batch.items()}
    if device.type == "cuda":
        torch.cuda.empty_cache()
        torch.cuda.reset_peak_memory_stats(device)

    def sync():
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        return time.perf_counter()

    autocast = torch.autocast(device.type, dtype=torch.bfloat16) if bf16 else contextlib.nullcontext()
    for n in range(steps + 1):
        t0 = sync()
        with autocast:
            embeds = model.embed(batch["input_ids"], batch["pixel_values"], batch["moc_keep"], batch["moc_lengths"])
        t1 = sync()
        with autocast:
            loss = model(inputs_embeds=embeds, attention_mask=batch["attention_mask"], labels=batch["labels"]).loss
        loss.backward()
        t2 = sync()
        optimizer.step()
        optimizer.zero_grad(set_to_none=True)
        t3 = sync()
        if n:  # the first step warms up (kernels, allocator, optimizer state)
            variant.vit.append(t1 - t0)
            variant.llm.append(t2 - t1)
            variant.optimizer.append(t3 - t2)
    variant.peak = max(variant.peak, peak_bytes(device))
    del optimizer


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    import torch
    from rich.console import Console

    from litevlp_train import moc
    from litevlp_train.data import make_collator

    if args.threads:
        torch.set_num_threads(args.threads)
    console = Console(width=120)
    device = torch.device(args.device or ("cuda" if torch.cuda.is_available() else "cpu"))
    bf16 = args.bf16 and device.type == "cuda"
    config, encoder, features, tasks = load_batch(args)
    model = build_model(args, config, device)
    n_params = sum(p.numel() for p in model.parameters())
    console.print(
        f"{'tiny layers, 448-px images' if args.tiny else 'InternVL2-1B architecture'}: {n_params / 1e6:.1f} M "
        f"parameters, device {device} ({torch.cuda.get_device_name(device) if device.type == 'cuda' else 'CPU'}), "
        f"{'bf16 autocast' if bf16 else 'float32'}, attention {args.attn}, batch {len(features)} from "
        f"{len(tasks)} tasks ({', '.join(tasks)}), {args.rounds} x {args.steps} timed steps per variant"
    )
    variants = []
    for name, cfg in (("MOC", moc.MOCConfig()), ("no MOC", moc.MOCConfig(enabled=False))):
        batch = make_collator(model, encoder, cfg)(features)
        variants.append(Variant(name, batch, int(batch["attention_mask"].sum())))
    for r in range(args.rounds):
        for variant in variants if r % 2 == 0 else reversed(variants):
            run_round(model, variant, args.steps, device, bf16)
    report(console, variants, device)


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", required=True, type=Path, help="A litevlp-m conversion.")
    parser.add_argument("--batch", type=int, default=4, help="Samples per step (spread over tasks).")
    parser.add_argument("--steps", type=int, default=10, help="Timed steps per variant and round.")
    parser.add_argument("--rounds", type=int, default=2, help="Rounds; the variants alternate within each.")
    parser.add_argument("--tiny", action="store_true", help="Tiny layers, full-size images (the CPU smoke path).")
    parser.add_argument("--attn", default="sdpa", choices=["sdpa", "flash_attention_2", "eager"],
                        help="Attention implementation of the ViT and the LLM.")
    parser.add_argument("--no-bf16", dest="bf16", action="store_false", help="float32 steps on the GPU.")
    parser.add_argument("--gradient-checkpointing", action="store_true")
    parser.add_argument("--device", default=None, help="cuda, cpu (default: cuda when available).")
    parser.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's).")
    args = parser.parse_args(argv)
    if args.batch < 1 or args.steps < 1 or args.rounds < 1:
        sys.exit("error: --batch, --steps and --rounds must be at least 1")
    return args


def load_batch(args: argparse.Namespace):
    """The model config, the chat encoder, and `--batch` encoded samples spread over tasks (with their tasks)."""
    from litevlp_train.data import ChatEncoder, ConversationDataset, DataError, load_sets, spread_over_tasks
    from litevlp_train.presets import tiny_config
    from litevlp_train.processor import image_processor
    from litevlp_train.tokenizer import build_tokenizer, set_corpus, template_corpus

    try:
        tokenizer = build_tokenizer(list(template_corpus()) + list(set_corpus(args.data)),
                                    style="phrases" if args.tiny else "words")
    except DataError as err:
        sys.exit(f"error: {err}")
    config = tiny_config(tokenizer, image_size=448) if args.tiny else internvl2_1b_config(tokenizer)
    encoder = ChatEncoder(tokenizer, image_processor(448), config.image_seq_length)
    with tempfile.TemporaryDirectory(prefix="train-gpu-") as tmp:
        rows = load_sets([args.data], cache_dir=tmp)
        picks = spread_over_tasks(rows, args.batch)
        if not picks:
            sys.exit(f"error: {args.data} has no sample with more than one image; give a litevlp-m conversion")
        tasks = sorted({rows[i]["task"] for i in picks})
        dataset = ConversationDataset(rows, encoder)
        features = [dataset[i] for i in picks]
    return config, encoder, features, tasks


def build_model(args: argparse.Namespace, config, device):
    """The model on `device`, seeded, vision frozen (as the trainer does), in training mode."""
    import torch

    from litevlp_train.model import LiteVLPForConditionalGeneration, freeze_vision

    torch.manual_seed(0)
    try:
        model = LiteVLPForConditionalGeneration._from_config(config, attn_implementation=args.attn)
    except (ImportError, ValueError) as err:
        sys.exit(f"error: --attn {args.attn}: {str(err).splitlines()[0]}")
    model = model.to(device).train()
    freeze_vision(model)
    if args.gradient_checkpointing:
        model.gradient_checkpointing_enable(gradient_checkpointing_kwargs={"use_reentrant": False})
    return model


def report(console, variants: list[Variant], device) -> None:
    """Each variant's step split and memory, then MOC against no MOC."""
    for v in variants:
        keep = v.batch["moc_keep"]
        split = [statistics.median(x) * 1000 for x in (v.vit, v.llm, v.optimizer)]
        console.print(
            f"{v.name:6}: sequence {tuple(v.batch['input_ids'].shape)}, {v.tokens} tokens, image tokens "
            f"{int(keep.sum())}/{keep.numel()}; median step {v.step * 1000:.1f} ms (ViT+projector {split[0]:.1f}, "
            f"LLM fwd+bwd {split[1]:.1f}, optimizer {split[2]:.1f}), {v.tokens / v.step:,.0f} tokens/s, "
            f"peak memory {v.peak / 2**30:.2f} GiB"
        )
    with_moc, without = variants
    memory = f"peak memory {with_moc.peak / without.peak:.2f}" if device.type == "cuda" else (
        "peak memory: not comparable on CPU (process maximum)")
    console.print(
        f"with MOC / without: step time {with_moc.step / without.step:.2f}, LLM fwd+bwd "
        f"{statistics.median(with_moc.llm) / statistics.median(without.llm):.2f}, sequence length "
        f"{with_moc.batch['input_ids'].shape[1] / without.batch['input_ids'].shape[1]:.2f}, {memory} "
        f"(same process, same samples; medians)"
    )


if __name__ == "__main__":
    main()
