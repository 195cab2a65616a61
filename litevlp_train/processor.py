"""What a checkpoint carries besides its weights for reading images: InternVL's image processor (ImageNet
normalisation, as InternVL normalises) and `processor_config.json`, which `InternVLProcessor.from_pretrained` reads.
Every checkpoint this package writes (make-model, training's checkpoints and final model, merge, export-serving,
convert-internvl2) gets them through `save_processor`.
"""

from __future__ import annotations

from pathlib import Path

from vimagen.writers import write_json_atomic

IMAGE_MEAN = [0.485, 0.456, 0.406]  # ImageNet statistics, as InternVL normalises
IMAGE_STD = [0.229, 0.224, 0.225]


def image_processor(image_size: int, min_patches: int = 1, max_patches: int = 12):
    """InternVL's image processor (the PIL one) at `image_size`-pixel tiles: one tile per image unless a caller asks
    for dynamic tiling (`crop_to_patches`, up to `max_patches` tiles)."""
    from transformers.models.got_ocr2.image_processing_pil_got_ocr2 import GotOcr2ImageProcessorPil

    return GotOcr2ImageProcessorPil(
        size={"height": image_size, "width": image_size},
        crop_to_patches=False,
        min_patches=min_patches,
        max_patches=max_patches,
        image_mean=IMAGE_MEAN,
        image_std=IMAGE_STD,
    )


def save_processor(out: Path, tokenizer, processor, image_seq_length: int) -> None:
    """Tokenizer, image processor and processor_config.json (what `InternVLProcessor.from_pretrained` reads)."""
    tokenizer.save_pretrained(out)
    processor.save_pretrained(out)
    write_json_atomic(Path(out) / "processor_config.json",
                      {"processor_class": "InternVLProcessor", "image_seq_length": image_seq_length})
