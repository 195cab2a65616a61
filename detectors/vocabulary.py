"""The object names a scene shows: what label and spurious noise draw their wrong words from."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .base import Detection


@dataclass(frozen=True)
class Vocabulary:
    """Object names by id ((texture, shape)), and the sorted texture and shape words to draw wrong names from."""

    names: dict[int, tuple[str, str]]
    textures: tuple[str, ...]
    shapes: tuple[str, ...]

    @classmethod
    def of(cls, names: dict[int, tuple[str, str]], textures=(), shapes=()) -> Vocabulary:
        """The vocabulary of these objects, with extra words (e.g. a partition's pools) to draw from."""
        return cls(dict(names), tuple(sorted({t for t, _ in names.values()} | set(textures))),
                   tuple(sorted({s for _, s in names.values()} | set(shapes))))

    def name(self, det: Detection) -> tuple[str, str]:
        texture, shape = self.names.get(det.obj_id, ("", ""))
        return det.texture or texture, det.shape or shape

    @staticmethod
    def _other(words: tuple[str, ...], word: str, rng: np.random.Generator) -> str:
        options = [w for w in words if w != word]
        return options[int(rng.integers(len(options)))] if options else word

    def other_texture(self, texture: str, rng: np.random.Generator) -> str:
        return self._other(self.textures, texture, rng)

    def other_shape(self, shape: str, rng: np.random.Generator) -> str:
        return self._other(self.shapes, shape, rng)

    def new_name(self, rng: np.random.Generator) -> tuple[str, str]:
        """A (texture, shape) that no object has; any pair when every pair is taken."""
        taken = set(self.names.values())
        pairs = [(t, s) for t in self.textures for s in self.shapes if (t, s) not in taken]
        pairs = pairs or [(t, s) for t in self.textures for s in self.shapes] or [("red", "block")]
        return pairs[int(rng.integers(len(pairs)))]
