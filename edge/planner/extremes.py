"""The carcass frame, touch and corner points P1..P6 and the hind-leg notch P7 (CUTTING.md).

All in the canonical view. Contour points are (u, v) float arrays; a chosen
point keeps its contour index so chains can start from the very same point.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from edge.errors import PlanError
from edge.planner.regions import moments

ACROSS_TABLE_RAD = math.pi / 4
TOUCH_TAU_SHARE = 0.02


def external_contour(mask01: np.ndarray) -> np.ndarray:
    """The external contour with every boundary pixel, (N, 2) float (u, v), OpenCV order, repeats kept."""
    contours, _ = cv2.findContours(mask01, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        raise PlanError("region_missing", "a region has no contour")
    c = max(contours, key=len)  # one component after clean-up; max guards against oddities
    return c.reshape(-1, 2).astype(np.float64)


def spine_axis(spine01: np.ndarray) -> float:
    """α of the carcass frame (radians, in (-45°, 45°]) from the reduced spine's second central moments.

    A principal axis more than 45° from the u axis before folding is a carcass
    lying across the table: implausible (the flips and the frame assume it along).
    """
    m, _, _ = moments(spine01)
    raw = 0.5 * math.atan2(2.0 * m["mu11"], m["mu20"] - m["mu02"])
    if abs(raw) > ACROSS_TABLE_RAD:
        raise PlanError("carcass_across_table",
                        f"the spine's axis lies {math.degrees(raw):.1f}° from the table's direction (> 45°)")
    # Folding into (-45°, 45°]: only an exact -45° moves, to +45°.
    return raw + math.pi / 2 if raw <= -ACROSS_TABLE_RAD else raw


@dataclass(frozen=True, eq=False)
class RegionFrame:
    """A region's contour in the carcass frame: p' = Rot(-α)(p - c) about the region's own centroid."""

    contour: np.ndarray  # (N, 2) canonical (u, v)
    u: np.ndarray  # (N,) u'
    v: np.ndarray  # (N,) v'
    theta: np.ndarray  # (N,) arc position as an angle, 2π t / perimeter
    own: np.ndarray  # (N,) arc length each point owns (half of each of its two segments)


def region_frame(mask01: np.ndarray, alpha: float) -> RegionFrame:
    contour = external_contour(mask01)
    m, u0, v0 = moments(mask01)
    d = contour - np.array([m["m10"] / m["m00"] + u0, m["m01"] / m["m00"] + v0])
    ca, sa = math.cos(alpha), math.sin(alpha)
    # The closing segment (last point back to the first) is a segment like the others.
    seg = np.hypot(*(np.roll(contour, -1, axis=0) - contour).T)
    perimeter = float(seg.sum())
    if perimeter <= 0.0:
        raise PlanError("degenerate_geometry", "a region's contour has no length")
    t = np.concatenate([[0.0], np.cumsum(seg[:-1])])
    return RegionFrame(
        contour=contour,
        u=ca * d[:, 0] + sa * d[:, 1],
        v=-sa * d[:, 0] + ca * d[:, 1],
        theta=2.0 * math.pi * t / perimeter,
        own=0.5 * (seg + np.roll(seg, 1)),
    )


def touch_point(f: RegionFrame, side: int) -> int:
    """Contour index of the touch point of the max-u' side (side = +1) or the min-u' side (side = -1).

    The weighted circular mean of arc position, weights decaying with the
    distance from the side; the point circularly nearest to it, an exact tie to
    the first in contour order.
    """
    tau = TOUCH_TAU_SHARE * float(f.u.max() - f.u.min())
    if tau <= 0.0:
        raise PlanError("degenerate_geometry", "a region has no extent along the carcass")
    s = side * f.u
    w = f.own * np.exp(-(s.max() - s) / tau)
    mean = math.atan2(float((w * np.sin(f.theta)).sum()), float((w * np.cos(f.theta)).sum()))
    gap = np.abs(np.mod(f.theta - mean + math.pi, 2.0 * math.pi) - math.pi)
    return int(np.argmin(gap))


def corner_point(f: RegionFrame) -> int:
    """Contour index nearest the rectangle's ventral-anterior corner (max u', max v'); a tie to the first."""
    d2 = (f.u - f.u.max()) ** 2 + (f.v - f.v.max()) ** 2
    return int(np.argmin(d2))


def carcass_normal(alpha: float) -> np.ndarray:
    """n = (-sin α, cos α): across the carcass, towards the belly."""
    return np.array([-math.sin(alpha), math.cos(alpha)])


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
        raise PlanError("no_notch", f"no column in the hind-leg notch window (body {length} px long)")
    k = max(3, int(math.floor(length / 100 + 0.5))) | 1
    # The median at the window's ends uses the real widths next to it (reading 3).
    smooth = running_median(widths, k)[lo:hi + 1]
    u = lo + int(np.argmin(smooth))  # argmin: a tie goes to the smallest u
    rows = np.flatnonzero(body01[:, u])
    return np.array([float(u), float(rows[-1])])
