"""How far a site model carries the spine's ends on (edge.segment.spine_ends), chosen on the bundles it
was trained on.

The adapted network stops short of the plant's spine label at one end or the
other on some carcasses and is exact on others; the cut's tolerance is 10 mm.
So the length is the one that brings the most whole plans within it on the
training bundles (then the most curves, then key points, then the shorter):
their masks are segmented once and each length of GRID_MM applied to the
same labels. The held-out bundles are not looked at: they are what the card
scores the choice on. Needs no torch (onnxruntime and the planner only).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from edge.errors import PlanError
from edge.planner import plan_bundle
from edge.segment import Segmenter
from edge.segment import preprocess as pp
from edge.segment.evaluate import TOLERANCE_MM, plan_errors, read_labelled
from edge.segment.spine_ends import extend_spine_ends

GRID_MM = (0, 1, 2, 3, 4, 5, 6, 7, 8)  # 1 mm is about half a pixel at 1280x720 from the cell's mount


def choose(model: Path, spine: tuple[str, str | None] | None, folders: list[Path], threads: int = 2,
           grid_mm: tuple[float, ...] = GRID_MM) -> dict:
    """{'mm': the length chosen, 'bundles': how many were planned from their truth, 'grid': one row per
    length (mm, plans, curves, keypoints, spine_iou)}. ``spine``: the strip network as the cell will run
    it with the model, None for none."""
    seg = Segmenter(model, intra_op_threads=threads, min_confidence={}, spine_pass=spine or False, spine_end_mm=0.0)
    cases = []
    for folder in folders:
        bundle = read_labelled(folder)
        truth = {k: bundle.truth[k] for k in ("body", "ribs", "spine")}
        try:
            ref = plan_bundle(bundle, truth)
        except PlanError:  # the planner refuses the truth itself: nothing to compare with
            continue
        cases.append((bundle, truth, ref, seg.labels(bundle.color_bgr, bundle.depth_mm, bundle.camera)))
    grid = [_score(cases, mm) for mm in grid_mm]
    return {"mm": best_of(grid)["mm"], "bundles": len(cases), "grid": grid}


def best_of(grid: list[dict]) -> dict:
    """The row with the most whole plans, then curves, then key points; a tie goes to the shorter length."""
    return max(grid, key=lambda r: (r["plans"], r["curves"], r["keypoints"], -r["mm"]))


def _score(cases: list, mm: float) -> dict:
    plans = curves = keypoints = inter = union = 0
    for bundle, truth, ref, labels in cases:
        masks = pp.masks_from_labels(extend_spine_ends(labels, mm, bundle.depth_mm, bundle.camera))
        inter += int(np.count_nonzero(masks["spine"] & truth["spine"]))
        union += int(np.count_nonzero(masks["spine"] | truth["spine"]))
        try:
            errors = plan_errors(plan_bundle(bundle, masks), ref)
        except PlanError:  # refused: locates nothing
            continue
        c = sum(errors[k] <= TOLERANCE_MM for k in ref.curves_mm)
        k = sum(errors[k] <= TOLERANCE_MM for k in ref.keypoints_mm)
        curves, keypoints = curves + c, keypoints + k
        plans += c == len(ref.curves_mm) and k == len(ref.keypoints_mm)
    return {"mm": mm, "plans": plans, "curves": curves, "keypoints": keypoints,
            "spine_iou": round(inter / union, 4) if union else None}
