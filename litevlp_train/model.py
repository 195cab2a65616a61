"""LiteVLP: transformers' native InternVL with MOC's token dropping and run-length embedding.

The wrapper only swaps the image-context embeddings: the ViT and projector run on every tile, MOC keeps the
features of the non-static blocks (plus their length embedding), and the LLM gets `inputs_embeds`. Checkpoints are
the native HF layout (`InternVLForConditionalGeneration` loads them too, ignoring `moc_length_embedding`).
"""

from __future__ import annotations

import json
from pathlib import Path

import torch
from transformers import InternVLForConditionalGeneration

from . import moc
from .constants import IGNORE_INDEX


class ModelError(ValueError):
    """A checkpoint that cannot be loaded (the message names the fix)."""


class LiteVLPForConditionalGeneration(InternVLForConditionalGeneration):
    _keys_to_ignore_on_load_missing = [r"moc_length_embedding\..*"]

    def __init__(self, config):
        super().__init__(config)
        max_run = getattr(config, "moc_max_run", moc.DEFAULT_MAX_RUN)
        config.moc_max_run = max_run
        self.moc_length_embedding = moc.LengthEmbedding(max_run, config.text_config.hidden_size)
        self.moc_stats = {"image_tokens": 0, "kept_tokens": 0, "tokens": 0}
        self.grounding_stats = {"loss_sum": 0.0, "batches": 0}
        # Grounding supervision (litevlp_train.grounding): a texture and a shape class per image token, read from
        # the projected features by one linear layer (its first outputs are the textures, then the shapes).
        classes = len(getattr(config, "grounding_textures", None) or []) + len(getattr(config, "grounding_shapes", None) or [])
        self.grounding_head = torch.nn.Linear(config.text_config.hidden_size, classes + 2) if classes else None
        self.post_init()

    def add_grounding_head(self, textures: list[str], shapes: list[str], weight: float) -> None:
        """A fresh grounding head over `textures` and `shapes` (class 0 of each is background), recorded in the
        config so that the saved checkpoint loads with it. An existing head over the same classes is kept (a
        resumed run)."""
        textures, shapes = list(textures), list(shapes)
        self.config.grounding_weight = weight
        if self.grounding_head is not None and getattr(self.config, "grounding_textures", None) == textures \
                and getattr(self.config, "grounding_shapes", None) == shapes:
            return
        self.config.grounding_textures, self.config.grounding_shapes = textures, shapes
        generator = torch.Generator().manual_seed(0)  # the same head for the same classes: runs repeat
        head = torch.nn.Linear(self.config.text_config.hidden_size, len(textures) + len(shapes) + 2)
        with torch.no_grad():
            head.weight.normal_(0.0, self.config.text_config.initializer_range, generator=generator)
            head.bias.zero_()
        self.grounding_head = head.to(next(self.parameters()).device)

    def _init_weights(self, module):
        super()._init_weights(module)  # N(0, 0.02) for every nn.Embedding, the run-length table included
        if isinstance(module, moc.RunLengthTable):
            # transformers' guarded zeros_: a table loaded from a checkpoint is flagged initialised and stays.
            from transformers import initialization

            initialization.zeros_(module.weight)

    @property
    def moc_block(self) -> int:
        """Pixels per side of the square one LLM image token covers (patch / downsample ratio)."""
        patch = self.config.vision_config.patch_size
        patch = patch[0] if isinstance(patch, (list, tuple)) else patch
        return int(round(patch / self.config.downsample_ratio))

    def embed(
        self,
        input_ids: torch.Tensor,
        pixel_values: torch.Tensor | None = None,
        moc_keep: torch.Tensor | None = None,
        moc_lengths: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Token embeddings with the (kept) projected image features at the image-context positions."""
        return self._embed(input_ids, pixel_values, moc_keep, moc_lengths)[0]

    def _embed(self, input_ids, pixel_values=None, moc_keep=None, moc_lengths=None):
        """(embeddings, every image token's projected features before MOC, or None)."""
        embeds = self.get_input_embeddings()(input_ids)
        if pixel_values is None:
            return embeds, None
        features = self.model.get_image_features(pixel_values=pixel_values, return_dict=True).pooler_output
        features = features.reshape(-1, features.shape[-1])
        projected = features
        if moc_keep is not None:
            features = moc.compress(features, moc_keep, moc_lengths, self.moc_length_embedding)
        mask = input_ids == self.config.image_token_id
        if int(mask.sum()) != features.shape[0]:
            raise ValueError(f"{int(mask.sum())} image-context tokens but {features.shape[0]} image features")
        return embeds.masked_scatter(mask.unsqueeze(-1), features.to(embeds.dtype)), projected

    def grounding_loss(self, projected: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
        """Cross-entropy of the grounding head, texture and shape summed, over the labelled image tokens
        (labels: (tokens, 2); IGNORE_INDEX is ignored)."""
        logits = self.grounding_head(projected.to(self.grounding_head.weight.dtype)).float()
        labels = labels.to(logits.device)
        split = len(self.config.grounding_textures) + 1
        ce = torch.nn.functional.cross_entropy
        loss = ce(logits[:, :split], labels[:, 0], ignore_index=IGNORE_INDEX) + ce(
            logits[:, split:], labels[:, 1], ignore_index=IGNORE_INDEX)
        self.grounding_stats["loss_sum"] += float(loss.detach())
        self.grounding_stats["batches"] += 1
        return loss

    def forward(
        self,
        input_ids=None,
        pixel_values=None,
        attention_mask=None,
        inputs_embeds=None,
        labels=None,
        moc_keep=None,
        moc_lengths=None,
        grounding_labels=None,
        **kwargs,
    ):
        aux = None
        if inputs_embeds is None:
            inputs_embeds, projected = self._embed(input_ids, pixel_values, moc_keep, moc_lengths)
            if grounding_labels is not None and self.grounding_head is not None and projected is not None \
                    and bool((grounding_labels != IGNORE_INDEX).any()):
                aux = self.grounding_loss(projected, grounding_labels)
            if pixel_values is not None and self.training:
                image = int((input_ids == self.config.image_token_id).sum())
                self.moc_stats["kept_tokens"] += image
                self.moc_stats["image_tokens"] += image if moc_keep is None else int(moc_keep.numel())
                real = attention_mask.sum() if attention_mask is not None else input_ids.numel()
                self.moc_stats["tokens"] += int(real)
        outputs = super().forward(inputs_embeds=inputs_embeds, attention_mask=attention_mask, labels=labels, **kwargs)
        if aux is not None and outputs.loss is not None:
            outputs.loss = outputs.loss + getattr(self.config, "grounding_weight", 1.0) * aux
        return outputs


def _share_native_key_mapping() -> None:
    """Give LiteVLP the native class's checkpoint key mapping. transformers 5 applies a model type's mapping
    (InternVL's: language_model.lm_head -> lm_head, language_model -> model.language_model, ...) only to its own
    classes, so without this a subclass loads the -hf checkpoints (and what `InternVLForConditionalGeneration`
    saves) with a freshly initialised lm_head. Old LiteVLP checkpoints (lm_head.weight at the top) load as before."""
    from transformers.conversion_mapping import (
        get_checkpoint_conversion_mapping,
        register_checkpoint_conversion_mapping,
    )

    mapping = get_checkpoint_conversion_mapping("internvl")
    if mapping is not None:
        register_checkpoint_conversion_mapping(LiteVLPForConditionalGeneration.__name__, mapping, overwrite=True)


_share_native_key_mapping()


def check_native(path: str | Path) -> None:
    """Raise ModelError unless `path` is a native (-hf layout) InternVL checkpoint directory."""
    config = Path(path) / "config.json"
    try:
        model_type = json.loads(config.read_text()).get("model_type")
    except (FileNotFoundError, NotADirectoryError):
        if (Path(path) / "adapter_config.json").exists():
            raise ModelError(f"{path} is a LoRA adapter; merge it into its base first: litevlp-train merge {path} "
                             "OUT") from None
        raise ModelError(f"{config} not found; give a local checkpoint directory (nothing is downloaded)") from None
    except (ValueError, AttributeError) as err:
        raise ModelError(f"{config} is not a JSON object ({err}); restore the checkpoint's config.json") from None
    if model_type == "internvl_chat":
        raise ModelError(
            f"{path} is an original InternVL2 checkpoint (remote-code layout); convert it first: "
            f"litevlp-train convert-internvl2 {path} OUT"
        )
    if model_type != "internvl":
        raise ModelError(f"{path} holds a {model_type!r} model; give a native InternVL checkpoint")
    weights = [p for p in ("model.safetensors", "model.safetensors.index.json", "pytorch_model.bin")
               if (Path(path) / p).is_file()]
    if not weights:
        raise ModelError(f"{path} holds config.json but no weights (model.safetensors); give a whole checkpoint")
    check_weights(path)


def check_weights(path: str | Path) -> None:
    """Raise ModelError when a checkpoint's safetensors files are cut short or not safetensors at all (a copy that
    stopped, a full disk): read from each file's header, without loading a tensor. Any HF checkpoint directory."""
    import struct

    path = Path(path)
    index = path / "model.safetensors.index.json"
    if index.is_file():
        try:
            names = sorted(set(json.loads(index.read_text())["weight_map"].values()))
        except (ValueError, KeyError, TypeError, AttributeError) as err:
            raise ModelError(f"{index} is not a safetensors index ({err}); restore the checkpoint") from None
    else:
        names = ["model.safetensors"] if (path / "model.safetensors").is_file() else []
    for name in names:
        shard = path / name
        try:
            size = shard.stat().st_size
            with shard.open("rb") as f:
                head = f.read(8)
                length = struct.unpack("<Q", head)[0] if len(head) == 8 else -1
                header = json.loads(f.read(length)) if 0 < length <= size - 8 else None
            end = max((int(t["data_offsets"][1]) for k, t in header.items() if k != "__metadata__"), default=0)
        except FileNotFoundError:
            raise ModelError(f"{shard} is missing (named by {index.name}); give a whole checkpoint") from None
        except (ValueError, KeyError, TypeError, AttributeError, IndexError, OSError):
            end = None
        if end is None or size < 8 + length + end:
            have = "not a safetensors file" if end is None else f"{size} bytes of {8 + length + end}"
            raise ModelError(f"{shard} is truncated or damaged ({have}); copy or save the checkpoint again")


def load_model(
    path: str | Path, dtype: torch.dtype | None = None, attn_implementation: str | None = None
) -> LiteVLPForConditionalGeneration:
    check_native(path)
    extra = {"attn_implementation": attn_implementation} if attn_implementation else {}
    return LiteVLPForConditionalGeneration.from_pretrained(path, dtype=dtype or torch.float32, **extra)


def freeze_vision(model: LiteVLPForConditionalGeneration) -> None:
    """LiteVLP's recipe: the ViT frozen; projector, LLM and the MOC length embedding trained."""
    model.model.vision_tower.requires_grad_(False)
