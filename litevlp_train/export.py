"""`litevlp-train export-serving CK OUT`: a trained checkpoint as a plain `InternVLForConditionalGeneration` one that
serving stacks (vLLM, SGLang, LMDeploy, TGI) and transformers load without this package.

The export drops what only LiteVLP knows: the MOC length embedding (its tensor and `moc_max_run`), so the served
model runs with MOC off: every image keeps all its tokens (256 per 448 tile) and no run-length vector is added.
That is the same computation as `litevlp:CK` with MOC disabled, token for token. A model trained with MOC sees,
served this way, the image tokens MOC dropped in training (on litevlp-m about half of them) and none of the length
signal: train with `--no-moc` for a model meant for a server, or evaluate a MOC model in process
(`vimagen eval --policy litevlp:CK`). Weights keep the checkpoint's dtype (servers cast, e.g. vLLM --dtype bfloat16).
"""

from __future__ import annotations

from pathlib import Path

from vimagen.writers import atomic_dir

LITEVLP_CONFIG_KEYS = ("moc_max_run",)


def export_serving(checkpoint: str | Path, out: str | Path) -> Path:
    """Write the plain checkpoint of `checkpoint` (a native LiteVLP or InternVL directory) to `out` (complete or
    absent: `writers.atomic_dir`). Raises ModelError / FileExistsError."""
    from transformers import InternVLForConditionalGeneration
    from transformers.utils import logging

    from .data import ChatEncoder
    from .model import check_native
    from .processor import save_processor

    checkpoint, out = Path(checkpoint), Path(out)
    check_native(checkpoint)  # a LoRA adapter is told to merge first
    if out.exists():
        raise FileExistsError(f"{out} exists; choose another OUT or remove it")
    level = logging.get_verbosity()
    logging.set_verbosity_error()  # the load report would list moc_length_embedding as unexpected: it is dropped
    try:
        plain = InternVLForConditionalGeneration.from_pretrained(checkpoint, dtype="auto")
    finally:
        logging.set_verbosity(level)
    for key in LITEVLP_CONFIG_KEYS:
        if hasattr(plain.config, key):
            delattr(plain.config, key)
    plain.config.architectures = [InternVLForConditionalGeneration.__name__]
    encoder = ChatEncoder.from_pretrained(checkpoint)
    with atomic_dir(out) as tmp:
        plain.save_pretrained(tmp)
        save_processor(tmp, encoder.tokenizer, encoder.image_processor, encoder.image_seq_length)
    return out
