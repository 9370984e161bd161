"""Region clean-up, plausibility and canonical orientation (CUTTING.md, Inputs)."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from edge.errors import PlanError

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


def centroid(mask01: np.ndarray) -> tuple[float, float]:
    m = cv2.moments(mask01, binaryImage=True)
    return m["m10"] / m["m00"], m["m01"] / m["m00"]


@dataclass(frozen=True, eq=False)
class Regions:
    body: np.ndarray  # uint8 0/1
    ribs: np.ndarray
    spine: np.ndarray


def clean_and_check(body: np.ndarray, ribs: np.ndarray, spine: np.ndarray) -> Regions:
    """Reduce each region and refuse an implausible carcass (never cut)."""
    shapes = {body.shape, ribs.shape, spine.shape}
    if len(shapes) != 1 or body.ndim != 2:
        raise PlanError("mask_shape_mismatch", f"masks must be 2-D and of one size, got {sorted(shapes)}")
    regions = {}
    for name, raw in (("body", body), ("ribs", ribs), ("spine", spine)):
        r = clean_region(raw)
        if not r.any():
            raise PlanError("region_missing", f"no {name} region in the masks")
        regions[name] = r
    b = regions["body"]
    body_area = int(b.sum())
    for name in ("ribs", "spine"):
        r = regions[name]
        area = int(r.sum())
        if area < MIN_SHARE_OF_BODY * body_area:
            raise PlanError("region_too_small",
                            f"{name} covers {100 * area / body_area:.2f} % of the body (< {100 * MIN_SHARE_OF_BODY:.0f} %)")
        outside = int((r & (1 - b)).sum())
        if outside > MAX_SHARE_OUTSIDE_BODY * area:
            raise PlanError("region_outside_body",
                            f"{100 * outside / area:.1f} % of the {name} lies outside the body (> {100 * MAX_SHARE_OUTSIDE_BODY:.0f} %)")
    return Regions(b, regions["ribs"], regions["spine"])


def orientation_flips(regions: Regions) -> tuple[bool, bool]:
    """(flip_vertical, flip_horizontal) that bring the carcass to the canonical view."""
    bu, bv = centroid(regions.body)
    su, sv = centroid(regions.spine)
    ru, _ = centroid(regions.ribs)
    # A vertical flip does not move any u, so the second decision is unaffected by the first.
    return sv > bv, ru < bu
