"""`litevlp:CHECKPOINT`, the policy `vimagen eval` and `vimagen sweep` load: one model per worker process, greedy
decoding with the KV cache, MOC and tiling as the checkpoint was trained (its `trained_on` record; MOC on and one
tile for a checkpoint without one). The prompt goes through the same `ChatEncoder` and `Collator` as training."""

from __future__ import annotations

from pathlib import Path

import torch
from PIL import Image

from . import moc
from .data import ChatEncoder, make_collator
from .model import ModelError, check_native, load_model


class LiteVLPPolicy:
    """Request -> answer text.

    Args:
        checkpoint: a native checkpoint directory (as `litevlp-train train` writes).
        max_new_tokens: the longest answer generated.
        moc_config: MOC at inference (default: as trained, from the checkpoint's record).
        device: "cpu", "cuda", ... (default: cuda when available).
        max_tiles: tiles per image (default: as trained, from the checkpoint's record).

    `record` is the checkpoint's TrainedOn (None where it has none).
    """

    def __init__(
        self,
        checkpoint: str | Path,
        max_new_tokens: int = 384,
        moc_config: moc.MOCConfig | None = None,
        device: str | None = None,
        max_tiles: int | None = None,
    ):
        from .trained_on import TrainedOn

        record = TrainedOn.read(checkpoint)
        self.device = torch.device(device or ("cuda" if torch.cuda.is_available() else "cpu"))
        dtype = torch.bfloat16 if self.device.type == "cuda" else torch.float32
        self.model = load_model(checkpoint, dtype=dtype).to(self.device).eval()
        self.encoder = ChatEncoder.from_pretrained(checkpoint, max_tiles or trained_tiles(record))
        self.collator = make_collator(self.model, self.encoder, moc_config or trained_moc(record), side="left")
        self.max_new_tokens = max_new_tokens
        self.record = record

    @classmethod
    def from_model(cls, model, encoder: ChatEncoder, max_new_tokens: int = 384,
                   moc_config: moc.MOCConfig | None = None) -> LiteVLPPolicy:
        """A policy over a model already in memory (evaluation during training): no copy, same device; MOC as the
        model's record says (the run's own settings), tiles as `encoder` has them (the run's)."""
        from .trained_on import CONFIG_KEY, TrainedOn

        policy = cls.__new__(cls)
        policy.device = next(model.parameters()).device
        policy.model = model
        policy.encoder = encoder
        record = TrainedOn.from_dict(getattr(getattr(model, "config", None), CONFIG_KEY, None))
        policy.collator = make_collator(model, encoder, moc_config or trained_moc(record), side="left")
        policy.max_new_tokens = max_new_tokens
        policy.record = record
        return policy

    def inputs(self, human: str, images, roles) -> dict[str, torch.Tensor]:
        """The model inputs of one request, as training's collator builds them (MOC's keep and lengths included)."""
        pictures = [image if isinstance(image, Image.Image) else Image.fromarray(image) for image in images]
        batch = self.collator([self.encoder.encode(human, None, pictures, roles)])
        return {k: v.to(self.device) for k, v in batch.items() if k != "labels"}

    def answer(self, human: str, images, roles) -> str:
        batch = self.inputs(human, images, roles)
        with torch.inference_mode():
            embeds = self.model.embed(
                batch["input_ids"], batch.get("pixel_values"), batch.get("moc_keep"), batch.get("moc_lengths")
            )
            tokens = self.model.generate(
                inputs_embeds=embeds,
                attention_mask=batch["attention_mask"],
                max_new_tokens=self.max_new_tokens,
                do_sample=False,
                eos_token_id=self.encoder.tokenizer.eos_token_id,
                pad_token_id=self.encoder.tokenizer.pad_token_id,
            )
        return self.encoder.tokenizer.decode(tokens[0], skip_special_tokens=True).strip()

    def __call__(self, request) -> str:
        return self.answer(request.human, request.images, request.image_roles)

    def close(self) -> None:
        self.model = None


def trained_moc(record) -> moc.MOCConfig:
    """MOC as a checkpoint was trained (its TrainedOn record); MOC's defaults where it records none."""
    return (record.moc_config() if record is not None else None) or moc.MOCConfig()


def trained_tiles(record) -> int:
    return (record.max_tiles if record is not None else None) or 1


def check(arg: str | None, **options) -> None:
    """Fail before `vimagen eval` writes anything when the checkpoint cannot be a LiteVLP one. Raises PolicyError."""
    from vimagen.evaluation.policies.base import PolicyError

    if not arg:
        raise PolicyError(
            "policy 'litevlp' needs a checkpoint: --policy litevlp:PATH (a directory from `litevlp-train train`)"
        )
    try:
        check_native(arg)
    except ModelError as err:
        raise PolicyError(f"policy 'litevlp': {err}") from None
    needed = ("tokenizer_config.json", "preprocessor_config.json")
    missing = [name for name in needed if not (Path(arg) / name).exists()]
    if missing:
        raise PolicyError(f"policy 'litevlp': {arg} lacks {', '.join(missing)}; give a checkpoint from `litevlp-train`")
    from .data import load_image_processor
    from .trained_on import TrainedOn, tile_size

    record = TrainedOn.read(arg)
    if record is not None and record.image_size:
        size = tile_size(load_image_processor(arg))
        if size != record.image_size:
            raise PolicyError(f"policy 'litevlp': {arg} was trained on {record.image_size}-pixel tiles but its "
                              f"preprocessor_config.json resizes to {size}; restore the checkpoint's image processor")


def request_defaults(arg: str | None) -> tuple[dict, str] | None:
    """What `vimagen eval` should default to for this checkpoint: ({format, image_order, max_history}, a phrase
    naming the source); None when the checkpoint records nothing (trained before the record, or elsewhere)."""
    from .trained_on import TrainedOn

    record = TrainedOn.read(arg) if arg else None
    if record is None or not record.request_defaults():
        return None
    return record.request_defaults(), f"checkpoint {arg} was trained on {record.text()}"


def make_policy(arg: str | None, **options) -> LiteVLPPolicy:
    """The registry's factory: `arg` is the checkpoint path; `device` and `max_tokens` (`vimagen eval --max-tokens`,
    the answer's token limit; `max_new_tokens` is the same) are read from the
    options, the rest (seed, timeout, ...) do not apply to a local greedy model."""
    check(arg)
    kwargs = {k: options[k] for k in ("device", "max_new_tokens") if options.get(k) is not None}
    if options.get("max_tokens") is not None:  # `vimagen eval --max-tokens N`
        kwargs["max_new_tokens"] = options["max_tokens"]
    return LiteVLPPolicy(arg, **kwargs)
