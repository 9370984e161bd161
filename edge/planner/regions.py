"""Region clean-up, plausibility and canonical orientation (CUTTING.md, Inputs)."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from edge.errors import PlanError
from edge.planner.closing import close_ellipse, ellipse_size

MIN_SHARE_OF_BODY = 0.02
MAX_SHARE_OUTSIDE_BODY = 0.10


def largest_component(mask: np.ndarray) -> np.ndarray:
    """Largest 8-connected component as uint8 0/1; a tie goes to the first label in raster order."""
    m = np.ascontiguousarray(mask, dtype=np.uint8)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
    if n <= 1:
        return np.zeros_like(m)
    areas = stats[1:, cv2.CC_STAT_AREA]
    best = np.flatnonzero(areas == areas.max()) + 1
    if len(best) > 1:
        # OpenCV's labelling order is not guaranteed raster order: decide by first pixel.
        flat = labels.ravel()
        best = [min(best, key=lambda lab: int(np.argmax(flat == lab)))]
    return (labels == best[0]).astype(np.uint8)


def fill_holes(mask01: np.ndarray) -> np.ndarray:
    """Fill background pockets not 4-connected to the border (the dual of 8-connected foreground)."""
    h, w = mask01.shape
    pad = np.zeros((h + 2, w + 2), np.uint8)
    pad[1:-1, 1:-1] = mask01
    flood = pad.copy()
    cv2.floodFill(flood, np.zeros((h + 4, w + 4), np.uint8), (0, 0), 2, flags=4)
    return (flood[1:-1, 1:-1] != 2).astype(np.uint8)


def clean_region(mask: np.ndarray) -> np.ndarray:
    return fill_holes(largest_component(mask))


def join_spine(spine: np.ndarray, body_length_px: int) -> np.ndarray:
    """The broken spine as one: pieces >= 10 % of the largest, closed with the ellipse, then reduced."""
    m = np.ascontiguousarray(spine, dtype=np.uint8)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
    if n <= 1:
        return np.zeros_like(m)
    areas = stats[1:, cv2.CC_STAT_AREA]
    keep = np.flatnonzero(10 * areas >= areas.max()) + 1  # integer form of "at least 10 %"
    if len(keep) < n - 1:
        m = np.isin(labels, keep).astype(np.uint8)
    return clean_region(close_ellipse(m, ellipse_size(body_length_px)))


def body_length(body01: np.ndarray) -> int:
    """L = u1 - u0 of a body mask."""
    cols = np.flatnonzero(body01.any(axis=0))
    return int(cols[-1] - cols[0])


def centroid(mask01: np.ndarray) -> tuple[float, float]:
    m = cv2.moments(mask01, binaryImage=True)
    return m["m10"] / m["m00"], m["m01"] / m["m00"]


@dataclass(frozen=True, eq=False)
class Regions:
    body: np.ndarray  # uint8 0/1
    ribs: np.ndarray
    spine: np.ndarray


def clean_and_check(body: np.ndarray, ribs: np.ndarray, spine: np.ndarray) -> Regions:
    """Reduce each region and refuse an implausible carcass (never cut).

    The codes are checked in the spec's order, each for R before S:
    region_missing, region_too_small, region_outside_body.
    """
    shapes = {body.shape, ribs.shape, spine.shape}
    if len(shapes) != 1 or body.ndim != 2:
        raise PlanError("mask_shape_mismatch", f"masks must be 2-D and of one size, got {sorted(shapes)}")
    b = clean_region(body)
    if not b.any():
        raise PlanError("region_missing", "no body region in the masks")
    r = clean_region(ribs)
    if not r.any():
        raise PlanError("region_missing", "no ribs region in the masks")
    s = join_spine(spine, body_length(b))
    if not s.any():
        raise PlanError("region_missing", "no spine region in the masks")
    body_area = int(b.sum())
    areas = {"ribs": int(r.sum()), "spine": int(s.sum())}
    for name in ("ribs", "spine"):
        if areas[name] < MIN_SHARE_OF_BODY * body_area:
            raise PlanError("region_too_small", f"{name} covers {100 * areas[name] / body_area:.2f} % "
                                                f"of the body (< {100 * MIN_SHARE_OF_BODY:.0f} %)")
    for name, x in (("ribs", r), ("spine", s)):
        outside = int((x & (1 - b)).sum())
        if outside > MAX_SHARE_OUTSIDE_BODY * areas[name]:
            raise PlanError("region_outside_body", f"{100 * outside / areas[name]:.1f} % of the {name} lies "
                                                   f"outside the body (> {100 * MAX_SHARE_OUTSIDE_BODY:.0f} %)")
    return Regions(b, r, s)


def orientation_flips(regions: Regions) -> tuple[bool, bool]:
    """(flip_vertical, flip_horizontal) that bring the carcass to the canonical view."""
    bu, bv = centroid(regions.body)
    su, sv = centroid(regions.spine)
    ru, _ = centroid(regions.ribs)
    # A vertical flip does not move any u, so the second decision is unaffected by the first.
    return sv > bv, ru < bu
