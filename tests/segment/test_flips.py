"""Flip averaging of the segment pass (Segmenter(flips=...))."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from edge.segment import Segmenter


@pytest.fixture(scope="module")
def image(sample_bundles):
    return cv2.imread(str(sample_bundles[0] / "color.png"))


def test_four_flips_make_the_labels_mirror_with_the_image(segmenter, image):
    """Averaged over the four mirror images, the network's answer no longer depends on which way
    the carcass lies: mirroring the photo mirrors the labels (up to the crop box's rounding)."""
    seg4 = Segmenter(segmenter.path, flips=4, min_confidence={})
    plain = Segmenter(segmenter.path, min_confidence={})
    for axis in (0, 1):
        mirrored = np.ascontiguousarray(np.flip(image, axis))
        a, b = seg4.labels(image), np.flip(seg4.labels(mirrored), axis)
        a1, b1 = plain.labels(image), np.flip(plain.labels(mirrored), axis)
        assert np.mean(a != b) < 0.5 * np.mean(a1 != b1)
        assert np.mean(a != b) < 2e-3


def test_two_flips_differ_from_none_and_keep_the_size(segmenter, image):
    one, two = (Segmenter(segmenter.path, flips=k, min_confidence={}).labels(image) for k in (1, 2))
    assert one.shape == two.shape == image.shape[:2]
    assert 0 < np.mean(one != two) < 0.02


def test_bad_flips_are_refused(segmenter):
    with pytest.raises(ValueError):
        Segmenter(segmenter.path, flips=3)
