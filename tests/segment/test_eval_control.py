"""The truth ±1 px control of the evaluation: what one pixel of boundary does to the plan."""

from __future__ import annotations

import numpy as np

from edge.planner import plan_bundle
from edge.segment.evaluate import TOLERANCE_MM, score, summarise
from edge.synth import generate_scene


def test_perfect_masks_succeed_and_the_control_moves_the_plan():
    bundle = generate_scene(910_001, size=(1280, 720), with_depth=True)
    truth = {k: bundle.truth[k] for k in ("body", "ribs", "spine")}
    row = score(910_001, truth, truth, lambda m: plan_bundle(bundle, m))
    assert row["success"] and row["keypoint_mm"] == 0.0 and row["curve_mm"] == 0.0
    eroded, dilated = row["one_px"]
    for c in (eroded, dilated):
        assert isinstance(c["success"], bool)
        # one pixel is about 1.5 mm here: the plan must move, and the comparison must see it
        assert 0.0 < c["keypoint_mm"] and 0.0 < c["curve_mm"]
        assert c["success"] == (c["keypoint_mm"] <= TOLERANCE_MM and c["curve_mm"] <= TOLERANCE_MM)
    summary = summarise([row])
    ctl = summary["truth_one_px"]
    assert ctl["success_rate"] == np.mean([eroded["success"], dilated["success"]])
    assert ctl["keypoint_mm_median"] == np.median([eroded["keypoint_mm"], dilated["keypoint_mm"]])


def test_located_rate_counts_points_and_curves_one_by_one():
    rows = [
        {"planned": True, "success": False, "errors_mm": {"P1": 3.0, "P2": 40.0, "G1": 2.0, "G2": 12.0}},
        {"planned": True, "success": False, "error": "no_notch"},  # a refused plan misses everything
        {"planned": False, "truth_error": "region_missing"},  # not counted at all
    ]
    for r in rows:
        r.update(iou={"carcass": 1.0, "ribs": 1.0, "spine": 1.0},
                 counts={"carcass": [1, 1], "ribs": [1, 1], "spine": [1, 1]})
    loc = summarise(rows)["located_rate"]
    assert loc == {"P1": 0.5, "P2": 0.0, "G1": 0.5, "G2": 0.0, "curves": 0.25}
