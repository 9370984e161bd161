"""The spine's joining closing (CUTTING.md, Inputs), computed fast and exactly.

The closing is the set closing with OpenCV's ellipse, outside the image being
background (the image border can neither join nor grow a piece): exactly
cv2.morphologyEx(MORPH_CLOSE) on the mask padded with zeros by k. OpenCV with a
k = 81 ellipse takes tens of milliseconds at 4K because a non-rectangular
kernel is applied row by row. The ellipse is instead the union of a few
centred rectangles Kj (its staircase: wider ones shorter), and

    dilate(X, ∪ Kj) = ∪ dilate(X, Kj),   erode(X, ∪ Kj) = ∩ erode(X, Kj),

each rectangle separable: a row pass widened step by step from the previous
rectangle's, then one column pass. The work is done on the pieces' bounding
box padded by k // 2, with zeros outside it for the erosion.
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np


def ellipse_size(length_px: int) -> int:
    """k = max(3, round(0.05 · L)) | 1 (the |1 makes half-up and half-even rounding agree)."""
    return max(3, int(round(0.05 * length_px))) | 1


@lru_cache(maxsize=16)
def ellipse_rectangles(k: int) -> tuple[tuple[int, int], ...]:
    """(half height, half width) of centred rectangles whose union is cv2's k×k ellipse, widest last.

    Derived from cv2's own kernel and checked to rebuild it, not assumed.
    """
    ellipse = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
    r = k // 2
    half = []
    for row in ellipse:
        on = np.flatnonzero(row)
        if len(on) == 0 or on[0] != r - (on[-1] - r) or len(on) != on[-1] - on[0] + 1:
            raise ValueError(f"ellipse {k}: a row is not one centred run")
        half.append(int(on[-1] - r))
    rects = []
    for a in sorted(set(half)):
        rows = [i for i, h in enumerate(half) if h >= a]
        if rows != list(range(rows[0], rows[-1] + 1)) or rows[0] != k - 1 - rows[-1]:
            raise ValueError(f"ellipse {k}: rows are not nested about the anchor")
        rects.append((r - rows[0], a))
    union = np.zeros_like(ellipse)
    for b, a in rects:
        union[r - b:r + b + 1, r - a:r + a + 1] = 1
    if not np.array_equal(union, ellipse):
        raise ValueError(f"ellipse {k}: the rectangles do not rebuild it")
    return tuple(rects)


def _union_of_rectangles(img: np.ndarray, rects: tuple[tuple[int, int], ...], op) -> np.ndarray:
    """op (cv2.dilate or cv2.erode) by each rectangle, combined (OR for dilate, AND for erode)."""
    combine = np.bitwise_or if op is cv2.dilate else np.bitwise_and
    border = {"borderType": cv2.BORDER_CONSTANT, "borderValue": 0}  # outside the window is background
    out, rows, a_done = None, img, 0
    for b, a in rects:
        if a > a_done:
            rows = op(rows, np.ones((1, 2 * (a - a_done) + 1), np.uint8), **border)
            a_done = a
        piece = op(rows, np.ones((2 * b + 1, 1), np.uint8), **border) if b else rows
        out = piece.copy() if out is None else combine(out, piece, out=out)
    return out


def close_ellipse(mask01: np.ndarray, k: int) -> np.ndarray:
    """Closing of a 0/1 mask with cv2's k×k ellipse, outside the image being background."""
    m = np.ascontiguousarray(mask01, dtype=np.uint8)
    out = np.zeros_like(m)
    x, y, w, h = cv2.boundingRect(m)
    if w == 0:
        return out
    r = k // 2
    # Padded by r, the dilation fits in the window; the erosion sees zeros beyond it, as it would.
    win = cv2.copyMakeBorder(np.ascontiguousarray(m[y:y + h, x:x + w]), r, r, r, r, cv2.BORDER_CONSTANT, value=0)
    rects = ellipse_rectangles(k)
    closed = _union_of_rectangles(_union_of_rectangles(win, rects, cv2.dilate), rects, cv2.erode)
    # The closing never leaves the pieces' bounding box (a kernel always fits beside it).
    out[y:y + h, x:x + w] = closed[r:r + h, r:r + w]
    return out
