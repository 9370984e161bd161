"""Aligned extreme points P1..P6 and the hind-leg notch P7 (CUTTING.md).

All in the canonical view. Contour points are (u, v) float arrays; a chosen
point keeps its contour index so chains can start from the very same point.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from edge.errors import PlanError

TIE_PX = 1.0
TILT_TIE_DEG = 0.001


def external_contour(mask01: np.ndarray) -> np.ndarray:
    """The external contour with every boundary pixel, (N, 2) float (u, v), OpenCV order."""
    contours, _ = cv2.findContours(mask01, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        raise PlanError("region_missing", "a region has no contour")
    c = max(contours, key=len)  # one component after clean-up; max guards against oddities
    return c.reshape(-1, 2).astype(np.float64)


def rectangle_tilt(contour: np.ndarray) -> tuple[float, float]:
    """(alpha_rad, longer side length) of the minimum-area rectangle.

    alpha is the edge direction folded into (-90°, 90°] with the smallest |φ|,
    a tie (within 0.001°) to the positive one, so alpha ∈ (-45°, 45°]. Derived
    from the corners because minAreaRect's own angle convention changed
    between OpenCV versions.
    """
    box = cv2.boxPoints(cv2.minAreaRect(contour.astype(np.float32))).astype(np.float64)
    best: float | None = None
    sides = []
    for i in range(4):
        du, dv = box[(i + 1) % 4] - box[i]
        sides.append(math.hypot(du, dv))
        if du == 0 and dv == 0:
            continue
        phi = math.degrees(math.atan2(dv, du))
        while phi <= -90.0:
            phi += 180.0
        while phi > 90.0:
            phi -= 180.0
        if best is None or abs(phi) < abs(best) - TILT_TIE_DEG:
            best = phi
        elif abs(abs(phi) - abs(best)) <= TILT_TIE_DEG and phi > best:
            best = phi
    if best is None:
        raise PlanError("degenerate_geometry", "region rectangle has no extent")
    return math.radians(best), max(sides)


@dataclass(frozen=True, eq=False)
class Extremes:
    """Aligned extreme points of one region, each as (point (u, v), contour index)."""

    contour: np.ndarray
    alpha_rad: float
    long_side_px: float
    min_u: tuple[np.ndarray, int]
    max_u: tuple[np.ndarray, int]
    max_v: tuple[np.ndarray, int]


def _pick(contour: np.ndarray, values: np.ndarray, extreme: float) -> tuple[np.ndarray, int]:
    tied = np.flatnonzero(np.abs(values - extreme) <= TIE_PX)
    pts = contour[tied]
    mean = pts.mean(axis=0)
    k = int(np.argmin(((pts - mean) ** 2).sum(axis=1)))  # argmin: an exact tie goes to the first
    idx = int(tied[k])
    return contour[idx], idx


def aligned_extremes(mask01: np.ndarray) -> Extremes:
    contour = external_contour(mask01)
    m = cv2.moments(mask01, binaryImage=True)
    c = np.array([m["m10"] / m["m00"], m["m01"] / m["m00"]])
    alpha, long_side = rectangle_tilt(contour)
    ca, sa = math.cos(alpha), math.sin(alpha)
    d = contour - c
    # p' = Rot(-alpha)(p - c)
    u_r = ca * d[:, 0] + sa * d[:, 1]
    v_r = -sa * d[:, 0] + ca * d[:, 1]
    return Extremes(
        contour=contour, alpha_rad=alpha, long_side_px=long_side,
        min_u=_pick(contour, u_r, u_r.min()),
        max_u=_pick(contour, u_r, u_r.max()),
        max_v=_pick(contour, v_r, v_r.max()),
    )


def normal_of_ribs(alpha_rad: float) -> np.ndarray:
    """Unit vector along the rib rectangle's near-vertical side (alpha + 90°), v positive."""
    n = np.array([math.cos(alpha_rad + math.pi / 2), math.sin(alpha_rad + math.pi / 2)])
    return n if n[1] > 0 else -n


def running_median(values: np.ndarray, k: int) -> np.ndarray:
    """Centred running median of odd width k; edges see the values beyond (caller pads)."""
    half = k // 2
    padded = np.pad(values, half, mode="constant", constant_values=0)
    windows = np.lib.stride_tricks.sliding_window_view(padded, k)
    return np.median(windows, axis=1)


def hind_leg_notch(body01: np.ndarray) -> np.ndarray:
    """P7: at the narrowest (smoothed) column in [u0 + L/4, u0 + L/2], the lowest body pixel."""
    widths = body01.sum(axis=0).astype(np.float64)
    cols = np.flatnonzero(widths > 0)
    u0, u1 = int(cols[0]), int(cols[-1])
    length = u1 - u0
    lo, hi = math.ceil(u0 + length / 4), math.floor(u0 + length / 2)
    if hi < lo:
        raise PlanError("notch_not_found", f"no column in the hind-leg notch window (body {length} px long)")
    k = max(3, int(math.floor(length / 100 + 0.5))) | 1
    # The median at the window's ends uses the real widths next to it (reading 3).
    smooth = running_median(widths, k)[lo:hi + 1]
    u = lo + int(np.argmin(smooth))  # argmin: a tie goes to the smallest u
    rows = np.flatnonzero(body01[:, u])
    return np.array([float(u), float(rows[-1])])
