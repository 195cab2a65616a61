"""`litevlp-train export-serving CK OUT`: a trained checkpoint as a plain `InternVLForConditionalGeneration` one that
serving stacks (vLLM) and transformers load without this package.

The export drops what only LiteVLP knows: the MOC length embedding (its tensor and `moc_max_run`), so the served
model runs with MOC off: every image keeps all its tokens and no run-length vector is added. That is the same
computation as `litevlp:CK` with MOC disabled, token for token. A checkpoint trained with MOC is refused unless
`drop_moc`: served, it would see the static tokens MOC dropped in training and none of the length signal, another
function than the one trained (train with `--no-moc` for a model meant for a server).

The image processor is written so that transformers' `InternVLProcessor` (what vLLM runs for this architecture)
tiles as training did: `max_patches` is the trained tile count and `crop_to_patches` is on only for dynamic tiling.
The processor's own default `crop_to_patches=True` then changes nothing: with `max_patches` 1 the image processor
never crops. `serving.json` holds the same settings as the `--mm-processor-kwargs` a vLLM command line passes.
Weights keep the checkpoint's dtype (servers cast, e.g. vLLM --dtype bfloat16).
"""

from __future__ import annotations

import copy
import json
from dataclasses import asdict, dataclass
from pathlib import Path

from vimagen.writers import atomic_dir

LITEVLP_CONFIG_KEYS = ("moc_max_run",)
SERVING_FILE = "serving.json"
LENGTH_EMBEDDING = "moc_length_embedding.embedding.weight"


class MOCTrained(ValueError):
    """export-serving of a checkpoint trained with MOC, without the flag that says to drop it."""


@dataclass(frozen=True)
class Serving:
    """How a server must run the export to see images as training did (written as serving.json).

    Args:
        mm_processor_kwargs: the image processor settings (vLLM `--mm-processor-kwargs`).
        tokens_per_image: LLM tokens of one image at the most tiles (<img>, the context tokens, </img>).
        moc_dropped: the checkpoint was trained with MOC and exported without it (`--drop-moc`).
    """

    mm_processor_kwargs: dict
    tokens_per_image: int
    moc_dropped: bool = False

    @classmethod
    def read(cls, directory: str | Path) -> Serving | None:
        try:
            d = json.loads((Path(directory) / SERVING_FILE).read_text())
        except (FileNotFoundError, NotADirectoryError, ValueError):
            return None
        return cls(dict(d.get("mm_processor_kwargs") or {}), int(d.get("tokens_per_image") or 0),
                   bool(d.get("moc_dropped")))


def processor_kwargs(max_tiles: int) -> dict:
    """The tiling of `max_tiles` in the image processor's own words (GotOcr2: crop_to_patches, min/max_patches)."""
    return {"crop_to_patches": max_tiles > 1, "min_patches": 1, "max_patches": max_tiles}


def trained_with_moc(checkpoint: str | Path) -> bool:
    """From the checkpoint's record; for one without it, whether its run-length embedding was trained (not zero)."""
    from safetensors import safe_open

    from .trained_on import TrainedOn

    record = TrainedOn.read(checkpoint)
    if record is not None and record.moc is not None:
        return bool(record.moc)
    for shard in sorted(Path(checkpoint).glob("*.safetensors")):
        with safe_open(shard, "pt") as f:
            if LENGTH_EMBEDDING in f.keys():
                return bool(f.get_tensor(LENGTH_EMBEDDING).abs().sum() > 0)
    return False


def export_serving(checkpoint: str | Path, out: str | Path, drop_moc: bool = False) -> Path:
    """Write the plain checkpoint of `checkpoint` (a native LiteVLP or InternVL directory) to `out` (complete or
    absent). Raises MOCTrained / ModelError / FileExistsError."""
    from .data import ChatEncoder
    from .model import check_native
    from .processor import save_processor
    from .tiny import _save_quietly
    from .trained_on import TrainedOn

    checkpoint, out = Path(checkpoint), Path(out)
    check_native(checkpoint)  # a LoRA adapter is told to merge first; truncated weights are named
    if out.exists():
        raise FileExistsError(f"{out} exists; choose another OUT or remove it")
    moc = trained_with_moc(checkpoint)
    if moc and not drop_moc:
        raise MOCTrained(f"{checkpoint} was trained with MOC (multi-observation compression), which no server runs: "
                         "served, it would see every static image token and no run lengths; add --drop-moc to export "
                         "it anyway (docs/training.md, section 7), or train for serving with --no-moc")
    plain = plain_model(checkpoint)
    record = TrainedOn.read(checkpoint)
    tiles = (record.max_tiles if record is not None else None) or 1
    encoder = ChatEncoder.from_pretrained(checkpoint, tiles)
    image_processor = copy.deepcopy(encoder.image_processor)
    kwargs = processor_kwargs(tiles)
    for key, value in kwargs.items():
        setattr(image_processor, key, value)
    # The most tiles an image gets: max_tiles, plus InternVL's thumbnail when it is cut into several.
    most = tiles + (1 if tiles > 1 else 0)
    serving = Serving(kwargs, encoder.image_seq_length * most + 2, bool(moc))
    with atomic_dir(out) as tmp:
        _save_quietly(plain, tmp)
        save_processor(tmp, encoder.tokenizer, image_processor, encoder.image_seq_length)
        (tmp / SERVING_FILE).write_text(json.dumps(asdict(serving), indent=2) + "\n")
    return out


def plain_model(checkpoint: Path):
    """The checkpoint as `InternVLForConditionalGeneration` without LiteVLP's keys, loaded without the load report
    (it would list moc_length_embedding as unexpected: it is dropped) or a progress bar (stderr is for errors)."""
    from transformers import InternVLForConditionalGeneration
    from transformers.utils import logging

    level, bars = logging.get_verbosity(), logging.is_progress_bar_enabled()
    logging.set_verbosity_error()
    logging.disable_progress_bar()
    try:
        plain = InternVLForConditionalGeneration.from_pretrained(checkpoint, dtype="auto")
    finally:
        logging.set_verbosity(level)
        if bars:
            logging.enable_progress_bar()
    for key in LITEVLP_CONFIG_KEYS:
        if hasattr(plain.config, key):
            delattr(plain.config, key)
    plain.config.architectures = [InternVLForConditionalGeneration.__name__]
    return plain
