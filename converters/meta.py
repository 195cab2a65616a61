"""A conversion's `meta.json`, read and checked in one place: what export, validate and a resume rely on.

`vimagen convert` writes it (convert.py) as the conversion goes: its options, its source, the shards it lists
and, per shard, the size and SHA-256 it was written with (`outputs`) and its source shard's (`inputs`), then the
counts once it is complete. Readers take a `ConversionMeta`, never the raw dict.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from .episodes import ConvertError

KIND = "conversations"
META = "meta.json"


def read_json(path: Path) -> dict | None:
    """A meta.json as a dict (a conversion's or a dataset's); None when absent. ConvertError when it is not a JSON
    object."""
    try:
        data = json.loads(path.read_text())
    except (FileNotFoundError, NotADirectoryError):
        return None
    except (ValueError, UnicodeDecodeError):
        raise ConvertError(f"{path} is not valid JSON; remove the directory and convert again") from None
    if not isinstance(data, dict):
        raise ConvertError(f"{path} is not a JSON object; remove the directory and convert again")
    return data


@dataclass(frozen=True)
class ConversionMeta:
    """A conversion directory's meta.json. Entries a hand edit broke read as absent (`shards`, `outputs` None);
    `data` is the whole file, which a resume updates and writes back."""

    data: dict

    @classmethod
    def read(cls, directory: str | Path) -> ConversionMeta | None:
        """The meta of `directory`; None when it has no meta.json of a conversion (absent, or another `kind`).
        Raises ConvertError (one line) for a meta.json that is not a JSON object."""
        data = read_json(Path(directory) / META)
        return cls(data) if data is not None and data.get("kind") == KIND else None

    @property
    def format(self) -> str | None:
        return self.data.get("format")

    @property
    def complete(self) -> bool:
        return bool(self.data.get("complete"))

    @property
    def options(self) -> dict:
        return self.data.get("options") or {}

    @property
    def source(self) -> dict:
        return self.data.get("source") or {}

    @property
    def shards(self) -> list[str] | None:
        """The shards it lists, in order; None when the entry is missing or is not a list of names."""
        names = self.data.get("shards")
        return names if isinstance(names, list) and all(isinstance(n, str) for n in names) else None

    @property
    def outputs(self) -> dict[str, dict] | None:
        """Per shard, what it was written with (bytes, sha256, source_sha256, samples); None when absent or edited
        into something else than a mapping (`outputs_edited`)."""
        outputs = self.data.get("outputs")
        return outputs if isinstance(outputs, dict) else None

    @property
    def outputs_edited(self) -> bool:
        return "outputs" in self.data and self.outputs is None

    @property
    def inputs(self) -> dict[str, str]:
        return self.data.get("inputs") or {}

    def get(self, key: str, default=None):
        """Any other entry (the counts: samples, episodes, sets, tasks; command)."""
        return self.data.get(key, default)


def is_conversion(path: Path) -> bool:
    """Whether `path` is a directory `vimagen convert` wrote (its meta.json says so); a meta.json that does not read
    is no conversion's."""
    try:
        return path.is_dir() and ConversionMeta.read(path) is not None
    except (OSError, ValueError):  # ConvertError is a ValueError
        return False
