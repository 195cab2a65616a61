"""What a checkpoint was trained on: the request format, litevlp-m's image order and history length, the sets, and
how its images were seen (MOC's settings, tiles per image, the tile size).

Recorded in the checkpoint's config.json (key `vimagen_trained_on`, so every checkpoint-N, the final model and an
export carry it) from the sets' meta.json; a LoRA run's directories have it as trained_on.json. The `litevlp:`
policy hands it to `vimagen eval` as the request defaults, and `vimagen eval` refuses a `--format` that differs
unless `--force-format`. The `litevlp:` policy and the closed loop during training run MOC and tiling as recorded;
`export-serving` refuses a MOC-trained checkpoint and writes the recorded tiling into the processor config.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

from vimagen.writers import write_json_atomic

CONFIG_KEY = "vimagen_trained_on"
RECORD_FILE = "trained_on.json"  # beside a LoRA adapter, which has no model config.json


@dataclass(frozen=True)
class TrainedOn:
    """The request layout a model learned.

    Args:
        format: the main conversation format (d-inbc, inbc, litevlp-s, litevlp-m); None when the sets mix several
            or hold auxiliary questions only.
        image_order: litevlp-m's "collection" or "interleaved" (None for other formats).
        max_history: litevlp-m's earlier observations as images (None for other formats).
        sets: the converted sets' own formats, in the order given (aux sets named as such).
        moc: trained with MOC (None: not recorded, a checkpoint from before the record).
        moc_eps, moc_scope: MOC's static-block threshold and scope (as `--moc_eps`, `--moc_scope`).
        max_tiles: tiles per image (1: one tile; >1: InternVL's dynamic tiling up to that many).
        image_size: the tile size in pixels the image processor resized to.
    """

    format: str | None
    image_order: str | None = None
    max_history: int | None = None
    sets: tuple[str, ...] = ()
    moc: bool | None = None
    moc_eps: float | None = None
    moc_scope: str | None = None
    max_tiles: int | None = None
    image_size: int | None = None

    @classmethod
    def from_sets(cls, directories: Sequence[str | Path]) -> TrainedOn:
        from converters.meta import ConversionMeta
        from converters.samples import MAIN_FORMATS

        mains: list[tuple] = []
        names: list[str] = []
        for directory in directories:
            meta = ConversionMeta.read(directory)  # the sets were checked by data.conversation_shards
            options = meta.options if meta is not None else {}
            fmt = options.get("format")
            names.append(str(fmt))
            if fmt in MAIN_FORMATS:
                mains.append((fmt, options.get("image_order"), options.get("max_history")))
            elif options.get("mix"):  # an aux set mixed 1:1 with its D-inBC samples
                mains.append(("d-inbc", None, None))
        distinct = list(dict.fromkeys(mains))
        if len(distinct) != 1:
            return cls(None, sets=tuple(names))
        fmt, order, history = distinct[0]
        return cls(fmt, order, history, tuple(names))

    @classmethod
    def from_dict(cls, d: dict | None) -> TrainedOn | None:
        if not d:
            return None
        return cls(d.get("format"), d.get("image_order"), d.get("max_history"), tuple(d.get("sets") or ()),
                   d.get("moc"), d.get("moc_eps"), d.get("moc_scope"), d.get("max_tiles"), d.get("image_size"))

    def with_images(self, moc_config, max_tiles: int, image_processor) -> TrainedOn:
        """This record with how the images were seen: MOC's settings (moc.MOCConfig), tiles, the processor's size."""
        from dataclasses import replace

        return replace(self, moc=moc_config.enabled, moc_eps=moc_config.eps, moc_scope=moc_config.scope,
                       max_tiles=max_tiles, image_size=tile_size(image_processor))

    def moc_config(self):
        """The MOC settings trained with (moc.MOCConfig), or None where the record predates them."""
        from .moc import DEFAULT_EPS, MOCConfig

        if self.moc is None:
            return None
        return MOCConfig(bool(self.moc), DEFAULT_EPS if self.moc_eps is None else self.moc_eps,
                         self.moc_scope or "all")

    @classmethod
    def read(cls, checkpoint: str | Path) -> TrainedOn | None:
        """The record of a checkpoint directory (None for one trained before it was recorded, or elsewhere)."""
        for name, key in (("config.json", CONFIG_KEY), (RECORD_FILE, None)):
            try:
                d = json.loads((Path(checkpoint) / name).read_text())
            except (FileNotFoundError, json.JSONDecodeError):
                continue
            return cls.from_dict(d.get(key) if key else d)
        return None

    def write(self, directory: str | Path) -> None:
        """As RECORD_FILE (for a directory without a model config.json: a LoRA adapter's)."""
        write_json_atomic(Path(directory) / RECORD_FILE, self.to_dict())

    def to_dict(self) -> dict:
        d = asdict(self)
        d["sets"] = list(self.sets)
        return d

    def request_defaults(self) -> dict:
        """The eval options this record decides: format, and for litevlp-m image_order and max_history."""
        if self.format is None:
            return {}
        out: dict = {"format": self.format}
        if self.format == "litevlp-m":
            out.update(image_order=self.image_order, max_history=self.max_history)
        return out

    def layout(self, fmt: str) -> dict:
        """litevlp-m's image order and history as trained, for requests in `fmt` (EvalOptions' keywords); empty where
        `fmt` is not the format trained on, which then asks with its own defaults."""
        if fmt != self.format:
            return {}
        return {k: v for k, v in self.request_defaults().items() if k != "format" and v is not None}

    def text(self) -> str:
        if self.format is None:
            return f"mixed sets ({', '.join(self.sets)})"
        if self.format == "litevlp-m":
            return f"{self.format} (image order {self.image_order}, history {self.max_history})"
        return self.format


def tile_size(image_processor) -> int | None:
    """The tile size (pixels) of an image processor that resizes to a square (InternVL's GotOcr2 processors)."""
    size = getattr(image_processor, "size", None)
    height = size.get("height") if isinstance(size, dict) else getattr(size, "height", None)
    return int(height) if height else None
