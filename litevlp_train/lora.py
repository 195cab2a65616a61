"""LoRA fine-tuning through `peft` (the `lora` extra): adapters on the LLM's linear layers; the projector, MOC's
length embedding and (with `--grounding_weight`) the grounding head train in full (peft's `modules_to_save`), the
ViT and the rest of the LLM stay frozen (`--freeze_vision False` is refused with LoRA).

A LoRA run's checkpoints and final directory hold the adapter (adapter_config.json, adapter_model.safetensors),
the tokenizer, the image processor and `trained_on.json`; the base model is the one `adapter_config.json` names.
`litevlp-train merge LORA OUT` folds the adapter into the base weights: a plain native checkpoint that the
`litevlp:` policy, `export-serving` and transformers load; the grounding head, a training-only loss, is left out.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from vimagen.writers import atomic_dir

from .model import ModelError

DEFAULT_TARGETS = "q_proj,k_proj,v_proj,o_proj,gate_proj,up_proj,down_proj"  # Qwen2's attention and MLP
TRAINED_IN_FULL = ["multi_modal_projector", "moc_length_embedding"]
GROUNDING_HEAD = "grounding_head"  # trained in full too when the model has one (--grounding_weight)
ADAPTER_CONFIG = "adapter_config.json"


def require_peft():
    try:
        import peft
    except ImportError:
        raise ModelError("LoRA needs peft: pip install -e '.[lora]'") from None
    return peft


def is_adapter(path: str | Path) -> bool:
    return (Path(path) / ADAPTER_CONFIG).exists()


def apply_lora(model, r: int, alpha: float, targets: str = DEFAULT_TARGETS, dropout: float = 0.0):
    """The model wrapped with LoRA adapters of rank `r` on the LLM's `targets` (comma list of linear-layer names)."""
    peft = require_peft()
    names = [t.strip() for t in targets.split(",") if t.strip()]
    if r < 1 or not names:
        raise ModelError(f"--lora_r must be >= 1 and --lora_targets non-empty (got r={r}, targets={targets!r})")
    llm = {n.rsplit(".", 1)[-1] for n, _ in model.model.language_model.named_modules()}
    unknown = [n for n in names if n not in llm]
    if unknown:
        raise ModelError(f"--lora_targets {', '.join(unknown)}: no such layer in the LLM; choose among "
                         f"{DEFAULT_TARGETS}")
    config = peft.LoraConfig(
        r=r,
        lora_alpha=alpha,
        lora_dropout=dropout,
        # Only the LLM's layers: the ViT's attention has the same layer names.
        target_modules=rf"model\.language_model\..*\.({'|'.join(names)})",
        modules_to_save=TRAINED_IN_FULL + ([GROUNDING_HEAD] if getattr(model, GROUNDING_HEAD, None) is not None
                                           else []),
    )
    return peft.get_peft_model(model, config)


def peft_config(adapter: str | Path):
    """The adapter's config without the grounding head: the base model has none (it is added for training only),
    and a merged checkpoint is for evaluation and serving, where the head is never used."""
    from peft import PeftConfig

    config = PeftConfig.from_pretrained(str(adapter))
    if config.modules_to_save and GROUNDING_HEAD in config.modules_to_save:
        config.modules_to_save = [m for m in config.modules_to_save if m != GROUNDING_HEAD]
    return config


def base_model_path(adapter: str | Path) -> str:
    config = json.loads((Path(adapter) / ADAPTER_CONFIG).read_text())
    return config["base_model_name_or_path"]


def merge(adapter: str | Path, out: str | Path, base: str | Path | None = None) -> Path:
    """Fold a LoRA run (a final directory or a checkpoint-N) into its base model; write a native checkpoint to
    `out` (complete or absent: `writers.atomic_dir`). The paths are checked before peft is imported."""
    adapter, out = Path(adapter), Path(out)
    if not is_adapter(adapter):
        raise ModelError(f"{adapter} holds no {ADAPTER_CONFIG}; give a directory from a LoRA run (--lora_r)")
    if out.exists():
        raise FileExistsError(f"{out} exists; choose another OUT or remove it")
    base = Path(base) if base is not None else Path(base_model_path(adapter))
    if not (base / "config.json").exists():
        raise ModelError(f"the adapter's base model {base} is not there; give it with --base")
    require_peft()
    import warnings

    from peft import PeftModel

    from .data import ChatEncoder
    from .model import load_model
    from .processor import save_processor
    from .trained_on import CONFIG_KEY, TrainedOn

    with warnings.catch_warnings():  # peft names the grounding head's weights, left out on purpose, as unexpected
        warnings.filterwarnings("ignore", message=r".*unexpected adapter keys.*grounding_head")
        model = PeftModel.from_pretrained(load_model(base), adapter, config=peft_config(adapter)).merge_and_unload()
    record = TrainedOn.read(adapter)
    if record is not None:
        setattr(model.config, CONFIG_KEY, record.to_dict())
    from transformers import AutoTokenizer

    from .data import load_image_processor, read_image_seq_length

    # The adapter directory has the run's tokenizer and image processor; tokens per tile are the base model's.
    encoder = ChatEncoder(AutoTokenizer.from_pretrained(adapter), load_image_processor(adapter),
                          read_image_seq_length(base))
    with atomic_dir(out) as tmp:
        model.save_pretrained(tmp)
        if (base / "generation_config.json").exists() and not (tmp / "generation_config.json").exists():
            shutil.copy(base / "generation_config.json", tmp / "generation_config.json")
        save_processor(tmp, encoder.tokenizer, encoder.image_processor, encoder.image_seq_length)
    return out
