"""What a generation run has done, on disk as `manifest.json`: the job's options and every finished unit.

The manifest is rewritten atomically (temporary name, then rename) each time a unit's shard has been renamed into
place, so after any interruption it lists only shards that are complete. It is what makes a run resumable: the
same command finds it, checks the options agree and runs the units that are missing. A shard on disk that the
manifest does not list (the run was killed between the rename and the manifest write), or whose size or SHA-256
no longer match what the manifest recorded, is generated again.
"""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

from vimagen.generation.job import Job
from vimagen.writers import write_json_atomic

MANIFEST = "manifest.json"
META = "meta.json"
CARD = "README.md"
FORMAT = 1


@dataclass(frozen=True)
class Failure:
    """A seed whose oracle episode failed, and why; it is never retried."""

    seed: int
    reason: str


@dataclass
class UnitRecord:
    """One finished unit: its shard, what it holds and what it cost."""

    shard: str
    task: str
    partition: str
    unit: int
    first_seed: int
    episodes: int
    actions: int
    seeds_tried: int
    failures: list[Failure]
    seconds: float
    bytes: int
    sha256: str = ""  # of the shard file; what a resume checks before it keeps the shard ("" in older manifests)

    @classmethod
    def from_dict(cls, d: dict) -> "UnitRecord":
        return cls(**{**d, "failures": [Failure(**f) for f in d["failures"]]})

    def contradiction(self) -> str | None:
        """What in this record cannot be true of any unit generate finished (its counts were edited), or None."""
        if min(self.episodes, self.actions, self.seeds_tried) < 0:
            return "a negative count"
        if self.seeds_tried != self.episodes + len(self.failures):
            return (f"{self.episodes} episodes and {len(self.failures)} failed seeds, but {self.seeds_tried} seeds "
                    f"tried")
        if self.actions < self.episodes:
            return f"{self.actions} actions for {self.episodes} episodes"
        return None


@dataclass
class Manifest:
    """The job's fingerprint (every option that decides which episodes the output holds) and its done units."""

    job: dict
    command: str
    units_planned: int
    units: dict[str, UnitRecord] = field(default_factory=dict)
    wall_seconds: float = 0.0  # summed over every run that worked on this output
    format: int = FORMAT

    @property
    def complete(self) -> bool:
        return len(self.units) == self.units_planned

    @property
    def episodes(self) -> int:
        return sum(u.episodes for u in self.units.values())

    @property
    def actions(self) -> int:
        return sum(u.actions for u in self.units.values())

    def to_dict(self) -> dict:
        d = asdict(self)
        d["units"] = {name: asdict(u) for name, u in sorted(self.units.items())}
        d["complete"] = self.complete
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "Manifest":
        if d.get("format") != FORMAT:
            raise ValueError(f"manifest format {d.get('format')!r} is not {FORMAT}")
        return cls(d["job"], d["command"], d["units_planned"],
                   {name: UnitRecord.from_dict(u) for name, u in d["units"].items()}, d["wall_seconds"])

    def save(self, out_dir: Path) -> bool:
        """Write manifest.json unless it already says the same; returns whether it wrote."""
        return write_json_atomic(out_dir / MANIFEST, self.to_dict())

    def missing(self) -> list[str]:
        """The planned shards not done yet, in plan order (empty when complete or when the job is unusable)."""
        try:
            planned = [u.shard_name for u in Job.from_fingerprint(self.job).units()]
        except (KeyError, TypeError, ValueError):
            return []
        return [name for name in planned if name not in self.units]


def load_manifest(out_dir: Path) -> Manifest:
    """The manifest of an output directory; ValueError naming the problem if it is missing or unreadable."""
    path = Path(out_dir) / MANIFEST
    if not path.exists():
        raise ValueError(f"{out_dir} has no {MANIFEST}: it is not an output of `vimagen generate`")
    try:
        return Manifest.from_dict(json.loads(path.read_text()))
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as err:
        raise ValueError(f"{path} is unreadable ({err}); pass --overwrite to generate the dataset anew") from None


def differing(a: dict, b: dict, prefix: str = "") -> list[tuple[str, object, object]]:
    """(dotted key, value in a, value in b) for every leaf on which two nested dicts differ (None: absent)."""
    out = []
    for key in sorted(set(a) | set(b), key=str):
        va, vb = a.get(key), b.get(key)
        if isinstance(va, dict) and isinstance(vb, dict):
            out += differing(va, vb, f"{prefix}{key}.")
        elif va != vb:
            out.append((f"{prefix}{key}", va, vb))
    return out


def differences(a: dict, b: dict) -> list[str]:
    """The options on which two job fingerprints differ, as 'name: a -> b'."""
    return [f"{key}: {short(va)} -> {short(vb)}" for key, va, vb in differing(a, b)]


def short(value) -> str:
    if isinstance(value, list):
        value = ",".join(map(str, value))
    text = str(value)
    return text if len(text) <= 60 else text[:57] + "..."
