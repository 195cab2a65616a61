"""Object detectors: bounding boxes of named objects in a 256x128 view.

A detector answers "where is each of these objects in this image" with pixel boxes (`Detection`).
`ExactDetector` reads them off the recorded segmentation mask, as LLaRA's oracle detections do;
`NoisyDetector` wraps any detector and jitters its boxes with a seeded generator (LiteVLP's robustness study);
a learned detector would implement the same `Detector.detect`. How boxes become text (LLaRA's centre/size
arithmetic) is the converters' business.
"""

from .base import Detection, Detector
from .exact import ExactDetector
from .noisy import NoisyDetector

__all__ = ["Detection", "Detector", "ExactDetector", "NoisyDetector"]
