"""Object detectors: bounding boxes of named objects in a 256x128 view.

A detector answers "where is each of these objects in this image" with pixel boxes (`Detection`).
`ExactDetector` reads them off the recorded segmentation mask, as LLaRA's oracle detections do;
noise models wrap any detector with a seeded generator (LiteVLP's robustness study): `NoisyDetector` (`loc`, box
centres moved), `ScaleNoise`, `DropNoise`, `SpuriousNoise`, `LabelNoise`, composed from an option string such as
"loc=0.5,drop=0.1" by `parse_noise` (noise.py);
a learned detector would implement the same `Detector.detect`. How boxes become text (LLaRA's centre/size
arithmetic) is the converters' business.
"""

from .base import Detection, Detector
from .drop import DropNoise
from .exact import ExactDetector
from .label import LabelNoise
from .noise import NOISE_KINDS, NOISE_TARGETS, NoiseError, NoiseSpec, check_level, parse_noise
from .noisy import LocationNoise, NoisyDetector
from .scale import ScaleNoise
from .spurious import SpuriousNoise
from .vocabulary import Vocabulary

__all__ = ["NOISE_KINDS", "NOISE_TARGETS", "Detection", "Detector", "DropNoise", "ExactDetector", "LabelNoise",
           "LocationNoise", "NoiseError", "NoiseSpec", "NoisyDetector", "ScaleNoise", "SpuriousNoise", "Vocabulary",
           "check_level", "parse_noise"]
