import numpy as np
import pytest

from detectors import Detection, ExactDetector, NoisyDetector


def scene() -> np.ndarray:
    segm = np.full((128, 256), 255, np.uint8)
    segm[64:89, 118:139] = 5  # rows 64..88, columns 118..138
    segm[10:12, 3:4] = 7
    return segm


def test_exact_detector_reads_the_tight_box_of_each_id():
    found = ExactDetector().detect(scene(), [7, 5])
    assert found == [Detection(7, (3, 10, 3, 11)), Detection(5, (118, 64, 138, 88))]


def test_exact_detector_leaves_out_objects_it_does_not_see():
    assert ExactDetector().detect(scene(), [9, 5, 2]) == [Detection(5, (118, 64, 138, 88))]


def test_exact_detector_rejects_an_rgb_image():
    with pytest.raises(ValueError, match="2-D"):
        ExactDetector().detect(np.zeros((128, 256, 3), np.uint8), [1])


def test_noisy_detector_is_seeded_keeps_sizes_and_stays_in_the_image():
    segm = scene()
    a = NoisyDetector(ExactDetector(), 0.8, np.random.default_rng(3)).detect(segm, [5, 7])
    b = NoisyDetector(ExactDetector(), 0.8, np.random.default_rng(3)).detect(segm, [5, 7])
    assert a == b
    exact = ExactDetector().detect(segm, [5, 7])
    assert [d.obj_id for d in a] == [5, 7]
    assert a != exact
    for noisy, true in zip(a, exact):
        x1, y1, x2, y2 = noisy.box
        assert (x2 - x1, y2 - y1) == (true.box[2] - true.box[0], true.box[3] - true.box[1])
        assert 0 <= x1 <= x2 < 256 and 0 <= y1 <= y2 < 128


def test_noisy_detector_at_level_zero_is_the_inner_detector():
    segm = scene()
    assert NoisyDetector(ExactDetector(), 0.0, np.random.default_rng(0)).detect(
        segm, [5]
    ) == ExactDetector().detect(segm, [5])
    with pytest.raises(ValueError, match=">= 0"):
        NoisyDetector(ExactDetector(), -1, np.random.default_rng(0))
