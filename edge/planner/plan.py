"""Masks in, key points and curves out (CUTTING.md). Pure: no files, no ports."""

from __future__ import annotations

import math

import cv2
import numpy as np

from edge.planner.curves import chain_avoiding, chain_lower, densify, ray_to_edge
from edge.planner.extremes import aligned_extremes, hind_leg_notch, normal_of_ribs
from edge.planner.regions import clean_and_check, orientation_flips
from edge.planner.types import CURVES, KEYPOINTS, Orientation, PixelPlan, frozen_array

CROP_MARGIN_PX = 2


def _crop_box(*masks: np.ndarray) -> tuple[int, int, int, int]:
    """Union bounding box of the masks plus a margin: all the rules look only there."""
    union = masks[0] | masks[1] | masks[2]
    x, y, w, h = cv2.boundingRect(union)
    H, W = union.shape
    x0, y0 = max(0, x - CROP_MARGIN_PX), max(0, y - CROP_MARGIN_PX)
    x1, y1 = min(W, x + w + CROP_MARGIN_PX), min(H, y + h + CROP_MARGIN_PX)
    return x0, y0, x1, y1


def plan_masks(body: np.ndarray, ribs: np.ndarray, spine: np.ndarray) -> PixelPlan:
    """Plan P1..P7 and G1..G5 from three masks of one image (any dtype, nonzero = in)."""
    b, r, s = (np.asarray(m) != 0 for m in (body, ribs, spine))
    if b.ndim != 2 or b.shape != r.shape or b.shape != s.shape:
        from edge.errors import PlanError

        raise PlanError("mask_shape_mismatch", f"masks must be 2-D and of one size, got {b.shape}, {r.shape}, {s.shape}")
    H, W = b.shape
    if not (b.any() and r.any() and s.any()):
        # Let clean_and_check name the missing region.
        x0, y0, x1, y1 = 0, 0, W, H
    else:
        x0, y0, x1, y1 = _crop_box(b.view(np.uint8), r.view(np.uint8), s.view(np.uint8))
    crop = (slice(y0, y1), slice(x0, x1))
    regions = clean_and_check(b[crop].view(np.uint8), r[crop].view(np.uint8), s[crop].view(np.uint8))
    flip_v, flip_h = orientation_flips(regions)

    def canon(m: np.ndarray) -> np.ndarray:
        if flip_v:
            m = m[::-1]
        if flip_h:
            m = m[:, ::-1]
        return np.ascontiguousarray(m)

    B, R, S = canon(regions.body), canon(regions.ribs), canon(regions.spine)
    ch, cw = B.shape
    ex_r, ex_s = aligned_extremes(R), aligned_extremes(S)
    (p1, i1), (p2, i2), (p3, i3) = ex_r.min_u, ex_r.max_u, ex_r.max_v
    (p4, i4), (p5, i5), (p6, i6) = ex_s.min_u, ex_s.max_u, ex_s.max_v
    p7 = hind_leg_notch(B)
    n_r = normal_of_ribs(ex_r.alpha_rad)

    degenerate = math.hypot(*(p6 - p4)) < ex_s.long_side_px / 4
    p6_cut, i6_cut = (p5, i5) if degenerate else (p6, i6)

    g1 = np.vstack([p7, p4, ray_to_edge(B, p4, p4 - p7)])
    g2 = np.vstack([chain_lower(ex_s.contour, i4, i6_cut), ray_to_edge(B, p6_cut, p6_cut - p4)])
    g3 = np.vstack([ray_to_edge(B, p1, -n_r, stop01=S), p1, ray_to_edge(B, p1, n_r)])
    g4 = np.vstack([chain_avoiding(ex_r.contour, i1, i3, p2), ray_to_edge(B, p3, p3 - p1)])
    g5 = np.vstack([ray_to_edge(B, p2, p2 - p3, stop01=S), p2, chain_avoiding(ex_r.contour, i2, i3, p1)])

    def back(pts: np.ndarray) -> np.ndarray:
        """Canonical crop coordinates -> original image pixels."""
        out = np.array(pts, dtype=np.float64).reshape(-1, 2)
        if flip_h:
            out[:, 0] = (cw - 1) - out[:, 0]
        if flip_v:
            out[:, 1] = (ch - 1) - out[:, 1]
        out[:, 0] += x0
        out[:, 1] += y0
        return out

    points = dict(zip(KEYPOINTS, (p1, p2, p3, p4, p5, p6, p7)))
    keypoints = {k: tuple(float(x) for x in back(p)[0]) for k, p in points.items()}
    curves = {k: frozen_array(back(densify(g))) for k, g in zip(CURVES, (g1, g2, g3, g4, g5))}
    return PixelPlan(
        orientation=Orientation(bool(flip_v), bool(flip_h)),
        keypoints=keypoints,
        curves=curves,
        alpha_ribs_deg=math.degrees(ex_r.alpha_rad),
        alpha_spine_deg=math.degrees(ex_s.alpha_rad),
        degenerate_spine=bool(degenerate),
        image_size=(W, H),
    )
