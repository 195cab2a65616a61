"""Which detector describes each image of an episode: one detector, degraded by noise on the descriptions chosen.

Noise draws come from a generator derived from (task, partition, seed, image), where the image is a prompt asset
(by name) or observation t (the observation before step t): a sweep is reproducible, the same image gets the
same noisy boxes at every step that shows it and in `vimagen convert` and `vimagen eval` alike, and the draws of
one image do not depend on which other images were described before it. Levels do not enter the seed, so the
cells of a sweep share their random numbers (a level scales the same draws).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from detectors import Detector, ExactDetector, NoiseSpec, Vocabulary
from vimagen.rng import stable_hash

from .episodes import EpisodeRecord


@dataclass(frozen=True)
class Perception:
    detector: Detector = field(default_factory=ExactDetector)
    noise: NoiseSpec = field(default_factory=NoiseSpec)

    def _noisy(self, ep: EpisodeRecord, target: str, image: str) -> Detector:
        if not self.noise.applies_to(target):
            return self.detector
        rng = np.random.default_rng(np.random.SeedSequence(
            [stable_hash(ep.task), stable_hash(ep.partition), int(ep.seed), stable_hash(image)]))
        return self.noise.wrap(self.detector, rng, vocabulary(ep))

    def for_asset(self, ep: EpisodeRecord, name: str) -> Detector:
        """The detector of prompt asset `name`."""
        return self._noisy(ep, "prompt", f"asset:{name}")

    def for_observation(self, ep: EpisodeRecord, t: int) -> Detector:
        """The detector of observation t."""
        return self._noisy(ep, "observations", f"observation:{t}")


def vocabulary(ep: EpisodeRecord) -> Vocabulary:
    """The names of the episode's objects and the words they use (prompt-asset objects included)."""
    names = {o.obj_id: (o.texture, o.shape) for o in ep.objects}
    for asset in ep.assets:
        for o in asset.objects:
            names.setdefault(o.obj_id, (o.texture, o.shape))
    return Vocabulary.of(names)
