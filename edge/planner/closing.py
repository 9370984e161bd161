"""The spine's joining closing (CUTTING.md, Inputs), computed fast and exactly.

The closing is the set closing with OpenCV's ellipse: outside the image is
background, so the image border can neither join nor grow a piece. OpenCV's
own morphology with a k = 81 ellipse takes tens of milliseconds at 4K because
a non-rectangular kernel is applied row by row; the ellipse is instead the
union of a few centred rectangles (its staircase), and

    dilate(X, ∪ Kj) = ∪ dilate(X, Kj),   erode(X, ∪ Kj) = ∩ erode(X, Kj),

each rectangle being separable and fast. The work is done on the pieces'
bounding box padded by k, so that no kernel ever reaches the window's border.
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np


def ellipse_size(length_px: int) -> int:
    """k = max(3, round(0.05 · L)) | 1 (the |1 makes half-up and half-even rounding agree)."""
    return max(3, int(round(0.05 * length_px))) | 1


@lru_cache(maxsize=16)
def ellipse_rectangles(k: int) -> tuple[np.ndarray, ...]:
    """Rectangular kernels whose union is cv2's k×k ellipse (checked, not assumed)."""
    ellipse = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
    r = k // 2
    half = []
    for row in ellipse:
        on = np.flatnonzero(row)
        # Each row of the ellipse is one run centred on the anchor column.
        if len(on) == 0 or on[0] != r - (on[-1] - r) or len(on) != on[-1] - on[0] + 1:
            raise ValueError(f"ellipse {k}: a row is not one centred run")
        half.append(int(on[-1] - r))
    kernels = []
    for a in sorted(set(half)):
        rows = [i for i, h in enumerate(half) if h >= a]
        b0, b1 = rows[0], rows[-1]
        if rows != list(range(b0, b1 + 1)) or b0 != k - 1 - b1:
            raise ValueError(f"ellipse {k}: rows are not nested about the anchor")
        kernels.append(np.ones((b1 - b0 + 1, 2 * a + 1), np.uint8))
    union = np.zeros_like(ellipse)
    for ker in kernels:
        h, w = ker.shape
        union[r - h // 2:r + h // 2 + 1, r - w // 2:r + w // 2 + 1] = 1
    if not np.array_equal(union, ellipse):
        raise ValueError(f"ellipse {k}: the rectangles do not rebuild it")
    return tuple(kernels)


def close_ellipse(mask01: np.ndarray, k: int) -> np.ndarray:
    """Closing of a 0/1 mask with cv2's k×k ellipse, outside the image being background.

    Equals cv2.morphologyEx(zero-padded mask, MORPH_CLOSE, ellipse) cropped back.
    """
    m = np.ascontiguousarray(mask01, dtype=np.uint8)
    out = np.zeros_like(m)
    if not m.any():
        return out
    x, y, w, h = cv2.boundingRect(m)
    win = np.zeros((h + 2 * k, w + 2 * k), np.uint8)
    win[k:k + h, k:k + w] = m[y:y + h, x:x + w]
    kernels = ellipse_rectangles(k)
    dilated = cv2.dilate(win, kernels[0])
    for ker in kernels[1:]:
        dilated |= cv2.dilate(win, ker)
    closed = cv2.erode(dilated, kernels[0])
    for ker in kernels[1:]:
        closed &= cv2.erode(dilated, ker)
    # The closing never leaves the pieces' bounding box (a kernel fits beside it).
    out[y:y + h, x:x + w] = closed[k:k + h, k:k + w]
    return out
