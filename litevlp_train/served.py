"""`transformers:PATH`, a policy for `vimagen eval`: any HF-format image-text checkpoint (an `export-serving` output,
an -hf checkpoint) run in process the way a server runs it: `AutoProcessor` with the processor kwargs a vLLM
`--mm-processor-kwargs` flag passes (the checkpoint's serving.json, from export-serving), the checkpoint's chat
template over one user message of text and image parts in the order of the human turn's tags, and greedy
`generate`. It is the CPU stand-in for a vLLM server: what it answers, `openai:URL` in front of that server answers.
"""

from __future__ import annotations

from pathlib import Path

import torch
from PIL import Image


def _video_half_without_torchvision() -> dict:
    """Processor kwargs that let `AutoProcessor` build InternVL's processor where torchvision is absent (a CPU test
    machine; every vLLM install has it): its video processor needs torchvision and is never used for images, so a
    bare `BaseVideoProcessor` stands in. transformers hides the class its check expects without torchvision."""
    from transformers import processing_utils, video_processing_utils

    if not hasattr(processing_utils.transformers_module, "VideoProcessorMixin"):
        processing_utils.transformers_module.VideoProcessorMixin = video_processing_utils.VideoProcessorMixin
    return {"video_processor": video_processing_utils.BaseVideoProcessor()}


def load_processor(path: str | Path):
    """`AutoProcessor.from_pretrained(path)`, as vLLM loads it."""
    from transformers import AutoProcessor
    from transformers.utils import is_torchvision_available

    extra = {} if is_torchvision_available() else _video_half_without_torchvision()
    return AutoProcessor.from_pretrained(str(path), **extra)


def user_message(human: str, images) -> tuple[list[dict], list[Image.Image]]:
    """One user message: the human turn's text pieces and an image part where each tag stood, and the images in
    that order: the parts `openai:URL` sends a server (openai_chat.tagged_parts, its tag rule)."""
    from vimagen.evaluation.policies.openai_chat import tagged_parts

    ordered: list[Image.Image] = []

    def image_part(k: int) -> dict:
        image = images[k]
        ordered.append(image if isinstance(image, Image.Image) else Image.fromarray(image))
        return {"type": "image"}

    return [{"role": "user", "content": tagged_parts(human, len(images), image_part)}], ordered


class TransformersPolicy:
    """Request -> answer text through transformers alone.

    Args:
        path: an HF-format image-text checkpoint directory.
        processor_kwargs: what vLLM's `--mm-processor-kwargs` would pass (default: the checkpoint's serving.json).
        max_new_tokens: the longest answer generated.
        device: "cpu", "cuda", ... (default: cuda when available).
    """

    def __init__(self, path: str | Path, processor_kwargs: dict | None = None, max_new_tokens: int = 256,
                 device: str | None = None):
        from transformers import AutoModelForImageTextToText

        from .export import Serving

        serving = Serving.read(path)
        self.processor_kwargs = dict(serving.mm_processor_kwargs if serving else {}) if processor_kwargs is None \
            else dict(processor_kwargs)
        self.device = torch.device(device or ("cuda" if torch.cuda.is_available() else "cpu"))
        dtype = torch.bfloat16 if self.device.type == "cuda" else torch.float32
        self.processor = load_processor(path)
        self.model = AutoModelForImageTextToText.from_pretrained(str(path), dtype=dtype).to(self.device).eval()
        self.max_new_tokens = max_new_tokens

    def inputs(self, human: str, images) -> dict[str, torch.Tensor]:
        """The model inputs of one request: chat template, then the processor (image tokens and tiles)."""
        messages, ordered = user_message(human, images)
        text = self.processor.apply_chat_template(messages, tokenize=False, add_generation_prompt=True)
        batch = self.processor(text=text, images=ordered or None, return_tensors="pt", **self.processor_kwargs)
        return {k: v.to(self.device) for k, v in batch.items() if isinstance(v, torch.Tensor)}

    def answer(self, human: str, images) -> str:
        batch = self.inputs(human, images)
        tokenizer = self.processor.tokenizer
        with torch.inference_mode():
            tokens = self.model.generate(**batch, max_new_tokens=self.max_new_tokens, do_sample=False,
                                         eos_token_id=tokenizer.eos_token_id, pad_token_id=tokenizer.pad_token_id)
        return tokenizer.decode(tokens[0, batch["input_ids"].shape[1]:], skip_special_tokens=True).strip()

    def __call__(self, request) -> str:
        return self.answer(request.human, request.images)

    def close(self) -> None:
        self.model = None


def check(arg: str | None, **options) -> None:
    """Fail before `vimagen eval` writes anything when PATH cannot be loaded. Raises PolicyError."""
    from vimagen.evaluation.policies.base import PolicyError

    from .model import ModelError, check_weights

    if not arg:
        raise PolicyError("policy 'transformers' needs a checkpoint: --policy transformers:PATH (an HF-format "
                          "image-text checkpoint directory, e.g. from `litevlp-train export-serving`)")
    path = Path(arg)
    missing = [name for name in ("config.json", "preprocessor_config.json") if not (path / name).is_file()]
    if missing:
        raise PolicyError(f"policy 'transformers': {arg} lacks {', '.join(missing)}; give a local HF-format "
                          "checkpoint directory (nothing is downloaded)")
    if not any((path / name).is_file() for name in ("model.safetensors", "model.safetensors.index.json")):
        raise PolicyError(f"policy 'transformers': {arg} holds no model.safetensors; give a whole checkpoint")
    try:
        check_weights(path)
    except ModelError as err:
        raise PolicyError(f"policy 'transformers': {err}") from None


def request_defaults(arg: str | None) -> tuple[dict, str] | None:
    """The format an export's checkpoint was trained on (export-serving keeps the record in config.json)."""
    from .policy import request_defaults as recorded

    return recorded(arg)


def make_policy(arg: str | None, **options) -> TransformersPolicy:
    """The registry's factory: `arg` is the checkpoint path; `device` and `max_tokens` (`vimagen eval --max-tokens`)
    are read from the options."""
    from vimagen.evaluation.policies.base import PolicyError

    check(arg)
    kwargs = {"device": options.get("device")}
    if options.get("max_tokens") is not None:
        kwargs["max_new_tokens"] = options["max_tokens"]
    try:
        return TransformersPolicy(arg, **kwargs)
    except (OSError, ValueError, KeyError) as err:  # a config or processor transformers cannot read
        raise PolicyError(f"policy 'transformers': {arg} cannot be loaded ({type(err).__name__}: "
                          f"{str(err).splitlines()[0] if str(err) else ''}); give an HF-format image-text "
                          "checkpoint") from None
