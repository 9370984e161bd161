"""Rays, contour chains and the five cutting curves (CUTTING.md), canonical view."""

from __future__ import annotations

import math

import numpy as np

RAY_STEP_PX = 0.5
RAY_START_PX = 1.0


def ray_to_edge(body01: np.ndarray, a: np.ndarray, d: np.ndarray, stop01: np.ndarray | None = None) -> np.ndarray:
    """E(A, d) / E_S(A, d): the last march sample inside B (and before S) along d.

    Samples A + t·d/|d| for t = 1, 1.5, 2, ..., each computed from A (not
    accumulated); a sample's pixel is round-half-up, off the image is outside.
    Returns A itself when the first sample is already outside, or d is zero.
    """
    a = np.asarray(a, dtype=np.float64)
    norm = math.hypot(float(d[0]), float(d[1]))
    if norm == 0.0:
        return a.copy()
    step = np.asarray(d, dtype=np.float64) / norm
    h, w = body01.shape
    # Upper bound on the march: the image diagonal.
    n = int(math.ceil((math.hypot(w, h) + 2) / RAY_STEP_PX))
    t = RAY_START_PX + RAY_STEP_PX * np.arange(n)
    pts = a[None, :] + t[:, None] * step[None, :]
    iu = np.floor(pts[:, 0] + 0.5).astype(np.int64)
    iv = np.floor(pts[:, 1] + 0.5).astype(np.int64)
    inside = (iu >= 0) & (iu < w) & (iv >= 0) & (iv < h)
    ok = np.zeros(n, dtype=bool)
    ok[inside] = body01[iv[inside], iu[inside]] > 0
    if stop01 is not None:
        ok[inside] &= stop01[iv[inside], iu[inside]] == 0
    first_out = int(np.argmin(ok)) if not ok.all() else n
    if first_out == 0:
        return np.asarray(a, dtype=np.float64).copy()
    return pts[first_out - 1]


def _path_index(n: int, i: int, j: int, forward: bool) -> np.ndarray:
    """Contour indices from i to j, both ends included, forward (contour order) or backward."""
    if forward:
        return np.arange(i, i + ((j - i) % n) + 1) % n
    return np.arange(i, i - ((i - j) % n) - 1, -1) % n


def _path(contour: np.ndarray, i: int, j: int, forward: bool) -> np.ndarray:
    return contour[_path_index(len(contour), i, j, forward)]


def _length(path: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum()) if len(path) > 1 else 0.0


def _visits(path: np.ndarray, p: np.ndarray) -> bool:
    return bool(np.any(np.all(path == p, axis=1)))


def chain_avoiding(contour: np.ndarray, ia: int, ib: int, pc: np.ndarray) -> np.ndarray:
    """chain_X(Pa → Pb, not Pc): the contour path from index ia to ib that does not pass Pc.

    When Pc is an end point, or both paths visit it, the shorter path (reading 7).
    """
    fwd, bwd = _path(contour, ia, ib, True), _path(contour, ia, ib, False)
    on_f, on_b = _visits(fwd, pc), _visits(bwd, pc)
    is_end = bool(np.all(contour[ia] == pc) or np.all(contour[ib] == pc))
    if is_end or on_f == on_b:
        return fwd if _length(fwd) <= _length(bwd) else bwd
    return bwd if on_f else fwd


def chain_lower(contour: np.ndarray, v_frame: np.ndarray, ia: int, ib: int) -> np.ndarray:
    """chain_S(Pa → Pb, lower): of the two contour paths, the ventral one.

    Ventral: the larger mean v' in the carcass frame (v_frame, one per contour
    point), over every point of the path, both ends included; an exact tie
    takes the path in contour order.
    """
    fwd, bwd = (_path_index(len(contour), ia, ib, f) for f in (True, False))
    return contour[fwd] if v_frame[fwd].mean() >= v_frame[bwd].mean() else contour[bwd]


def densify(poly: np.ndarray, max_step_px: float = 1.0) -> np.ndarray:
    """Insert points so consecutive points are at most max_step_px apart; keeps every vertex."""
    poly = np.asarray(poly, dtype=np.float64)
    if len(poly) < 2:
        return poly.copy()
    d = np.diff(poly, axis=0)
    seg = np.hypot(d[:, 0], d[:, 1])
    keep = seg > 0  # repeated points add nothing
    a, d, seg = poly[:-1][keep], d[keep], seg[keep]
    k = np.maximum(1, np.ceil(seg / max_step_px).astype(np.int64))
    # For segment i, the points a_i + (j / k_i) d_i for j = 1..k_i.
    owner = np.repeat(np.arange(len(k)), k)
    j = np.arange(int(k.sum())) - np.repeat(np.cumsum(k) - k, k) + 1
    t = (j / k[owner])[:, None]
    return np.vstack([poly[:1], a[owner] + t * d[owner]])
