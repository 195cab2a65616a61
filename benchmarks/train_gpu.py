"""Full-size training step: InternVL2-1B's architecture from its config (random weights), a batch of real
litevlp-m samples, step time and peak memory with MOC and without, in the same run.

    python benchmarks/train_gpu.py --data DIR [--batch 4] [--steps 10] [--no-bf16] [--gradient-checkpointing]
    python benchmarks/train_gpu.py --data DIR --tiny       # the CPU smoke path: the tiny config, 2 steps

The architecture is InternVL2-1B's: InternViT-300M (448 px, patch 14, 24 layers, hidden 1024, qkv bias) +
pixel shuffle 0.5 + MLP projector + Qwen2-0.5B (hidden 896, 24 layers, 14 heads, 2 KV heads, vocab 151655,
untied embeddings); ViT frozen as in LiteVLP. No weights are needed: the point is time and memory. The text goes
through a tokenizer trained offline on the set (ids fit the 151655 vocabulary), so sequence lengths are close to,
not equal to, those of the real Qwen2 tokenizer. On a GPU the step is bf16 autocast over float32 master weights
(what `Trainer --bf16` does), AdamW; memory is torch.cuda.max_memory_allocated. On CPU the peak is the process's
maximum resident set (ru_maxrss), which also counts what the first variant left.
"""

from __future__ import annotations

import argparse
import contextlib
import resource
import statistics
import sys
import tempfile
import time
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


def peak_bytes(device) -> int:
    import torch

    if device.type == "cuda":
        return torch.cuda.max_memory_allocated(device)
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def run_variant(model, batch, steps: int, device, bf16: bool) -> tuple[float, int]:
    import torch

    optimizer = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=2e-5, weight_decay=0.01)
    batch = {k: v.to(device) for k, v in batch.items()}
    if device.type == "cuda":
        torch.cuda.empty_cache()
        torch.cuda.reset_peak_memory_stats(device)
    autocast = torch.autocast(device.type, dtype=torch.bfloat16) if bf16 else contextlib.nullcontext()
    times = []
    for _ in range(steps + 1):  # the first step warms up (kernels, allocator)
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        t0 = time.perf_counter()
        with autocast:
            loss = model(**batch).loss
        loss.backward()
        optimizer.step()
        optimizer.zero_grad(set_to_none=True)
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        times.append(time.perf_counter() - t0)
    return statistics.median(times[1:]), peak_bytes(device)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", required=True, type=Path, help="A litevlp-m conversion.")
    parser.add_argument("--batch", type=int, default=4)
    parser.add_argument("--steps", type=int, default=10)
    parser.add_argument("--tiny", action="store_true", help="The tiny config (CPU smoke path), 2 steps.")
    parser.add_argument("--no-bf16", dest="bf16", action="store_false", help="float32 steps on the GPU.")
    parser.add_argument("--gradient-checkpointing", action="store_true")
    parser.add_argument("--device", default=None, help="cuda, cpu (default: cuda when available).")
    args = parser.parse_args(argv)

    import torch
    from rich.console import Console

    from litevlp_train import moc
    from litevlp_train.data import ChatEncoder, ConversationDataset, DataError, load_sets
    from litevlp_train.model import LiteVLPForConditionalGeneration, freeze_vision
    from litevlp_train.tiny import build_tokenizer, image_processor, set_corpus, template_corpus, tiny_config
    from litevlp_train.train import make_collator

    console = Console()
    device = torch.device(args.device or ("cuda" if torch.cuda.is_available() else "cpu"))
    bf16 = args.bf16 and device.type == "cuda"
    steps = 2 if args.tiny else args.steps
    try:
        tokenizer = build_tokenizer(list(template_corpus()) + list(set_corpus(args.data)), phrases=args.tiny)
    except DataError as err:
        sys.exit(f"error: {err}")
    config = tiny_config(tokenizer, image_size=56) if args.tiny else internvl2_1b_config(tokenizer)
    size = config.vision_config.image_size[0]
    encoder = ChatEncoder(tokenizer, image_processor(size), config.image_seq_length)
    with tempfile.TemporaryDirectory(prefix="train-gpu-") as tmp:
        rows = load_sets([args.data], cache_dir=tmp)
        roles = rows["image_roles"]
        picks = [i for i in range(len(rows)) if len(roles[i]) > 1][: args.batch]
        dataset = ConversationDataset(rows, encoder)
        features = [dataset[i] for i in picks]
    torch.manual_seed(0)
    model = LiteVLPForConditionalGeneration(config).to(device).train()
    freeze_vision(model)
    if args.gradient_checkpointing:
        model.gradient_checkpointing_enable(gradient_checkpointing_kwargs={"use_reentrant": False})
    n_params = sum(p.numel() for p in model.parameters())
    console.print(
        f"{'tiny config' if args.tiny else 'InternVL2-1B architecture'}: {n_params / 1e6:.1f} M parameters, "
        f"device {device} ({torch.cuda.get_device_name(device) if device.type == 'cuda' else 'CPU'}), "
        f"{'bf16 autocast' if bf16 else 'float32'}, batch {len(features)}, {steps} timed steps"
    )
    results = {}
    for name, cfg in (("MOC", moc.MOCConfig()), ("no MOC", moc.MOCConfig(enabled=False))):
        batch = make_collator(model, encoder, cfg)(features)
        median, peak = run_variant(model, batch, steps, device, bf16)
        kept, total = int(batch["moc_keep"].sum()), batch["moc_keep"].numel()
        results[name] = (median, peak)
        console.print(
            f"{name:6}: sequence {tuple(batch['input_ids'].shape)}, image tokens {kept}/{total}, "
            f"median step {median:.3f} s, peak memory {peak / 2**30:.2f} GiB"
        )
    (t_moc, m_moc), (t_plain, m_plain) = results["MOC"], results["no MOC"]
    console.print(f"with MOC / without: step time {t_moc / t_plain:.2f}, peak memory {m_moc / m_plain:.2f}")


if __name__ == "__main__":
    main()
