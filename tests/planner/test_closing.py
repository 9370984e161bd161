"""The spine's joining closing equals OpenCV's closing with the spec's ellipse, bit for bit."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from edge.planner.closing import close_ellipse, ellipse_rectangles


def cv2_closing(mask01: np.ndarray, k: int) -> np.ndarray:
    """The spec's closing: cv2.morphologyEx with the ellipse, padded so the image border cannot matter."""
    ellipse = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
    return cv2.morphologyEx(np.pad(mask01, k), cv2.MORPH_CLOSE, ellipse)[k:-k, k:-k]


@pytest.mark.parametrize("k", [3, 5, 9, 15, 27, 37, 81])
def test_rectangles_rebuild_the_ellipse(k):
    ellipse = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
    union = np.zeros_like(ellipse)
    r = k // 2
    for b, a in ellipse_rectangles(k):
        union[r - b:r + b + 1, r - a:r + a + 1] = 1
    assert np.array_equal(union, ellipse)


@pytest.mark.parametrize("seed", range(12))
def test_closing_is_bit_equal_to_opencv_on_random_masks(seed):
    rng = np.random.default_rng(seed)
    k = int(rng.choice([3, 5, 9, 27, 37, 81]))
    h, w = (int(x) for x in rng.integers(30, 260, 2))
    m = (rng.random((h, w)) < rng.uniform(0.002, 0.06)).astype(np.uint8)
    if seed % 2:
        m = cv2.dilate(m, np.ones((int(rng.integers(2, 9)),) * 2, np.uint8))  # blobs with gaps between them
    if seed % 3 == 0:
        m[0, :] = 1  # touching the image border
    assert np.array_equal(close_ellipse(m, k), cv2_closing(m, k)), (seed, k)


def test_closing_of_a_broken_bar_joins_it_and_of_nothing_is_nothing():
    m = np.zeros((60, 300), np.uint8)
    m[20:40, 10:140] = 1
    m[20:40, 150:290] = 1
    out = close_ellipse(m, 27)
    assert out[24:36, 140:150].all() and np.array_equal(out, cv2_closing(m, 27))
    assert not close_ellipse(np.zeros((10, 10), np.uint8), 5).any()
