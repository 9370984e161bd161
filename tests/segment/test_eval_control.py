"""The evaluation's figures: the controls (spec noise, truth ±1 px) and the shares counted one by one."""

from __future__ import annotations

import numpy as np
import pytest

from edge.planner import plan_bundle
from edge.planner.types import CURVES, KEYPOINTS
from edge.segment.evaluate import TOLERANCE_MM, score, summarise
from edge.synth import generate_scene

NAMES = KEYPOINTS + CURVES


@pytest.fixture(scope="module")
def truth_row():
    bundle = generate_scene(910_001, size=(1280, 720), with_depth=True)
    truth = {k: bundle.truth[k] for k in ("body", "ribs", "spine")}
    plan = lambda m: plan_bundle(bundle, m)  # noqa: E731
    return score(910_001, truth, truth, plan), (truth, plan)


def test_perfect_masks_succeed_and_the_one_px_control_moves_the_plan(truth_row):
    row, _ = truth_row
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


def test_the_noise_control_moves_the_plan_and_is_seeded_by_the_scene(truth_row):
    row, (truth, plan) = truth_row
    noise = row["truth_noise"]
    assert set(noise["errors_mm"]) == set(NAMES)
    assert 0.0 < noise["keypoint_mm"] == max(noise["errors_mm"][k] for k in KEYPOINTS)
    assert noise["success"] == (noise["keypoint_mm"] <= TOLERANCE_MM and noise["curve_mm"] <= TOLERANCE_MM)
    assert score(910_001, truth, truth, plan)["truth_noise"] == noise
    assert score(910_002, truth, truth, plan)["truth_noise"] != noise
    s = summarise([row])["truth_noise"]
    assert s["plans"] == 1 and s["plans_within_tolerance"] == float(noise["success"])
    assert s["located_rate"] == {**{k: float(noise["errors_mm"][k] <= TOLERANCE_MM) for k in NAMES},
                                 "keypoints": s["keypoints_within_tolerance"], "curves": s["curves_within_tolerance"]}


def test_the_controls_are_measured_when_the_model_plan_is_refused(truth_row):
    _, (truth, plan) = truth_row
    empty_spine = {**truth, "spine": np.zeros_like(truth["spine"])}
    row = score(910_001, empty_spine, truth, plan)
    assert row["success"] is False and row["error"] == "region_missing"
    assert "errors_mm" in row["truth_noise"] and len(row["one_px"]) == 2


def _rows() -> list[dict]:
    near = dict.fromkeys(NAMES, 1.0)
    rows = [
        {"planned": True, "success": True, "errors_mm": near, "truth_noise": {"success": True, "errors_mm": near}},
        {"planned": True, "success": False, "errors_mm": {**near, "P2": 40.0, "G2": 12.0},
         "truth_noise": {"success": False, "errors_mm": {**near, "G4": 11.0}}},
        # a refused plan misses everything, its control still counts
        {"planned": True, "success": False, "error": "no_notch", "truth_noise": {"success": False, "error": "no_notch"}},
        # refused by the confidence gate: nothing is cut, nothing is located
        {"planned": True, "success": False, "unsure": True, "errors_mm": near, "truth_noise": {"success": True, "errors_mm": near}},
        {"planned": False, "truth_error": "region_missing"},  # not counted at all
    ]
    for r in rows:
        r.update(iou={"carcass": 1.0, "ribs": 1.0, "spine": 1.0},
                 counts={"carcass": [1, 1], "ribs": [1, 1], "spine": [1, 1]})
    return rows


def test_plans_key_points_and_curves_are_counted_one_by_one():
    s = summarise(_rows())
    assert s["planned_from_truth"] == 4
    assert s["plans_within_tolerance"] == s["success_rate"] == 0.25
    loc = s["located_rate"]
    assert loc["P2"] == 0.25 and loc["G2"] == 0.25 and loc["P1"] == 0.5 and loc["G4"] == 0.5
    assert s["keypoints_within_tolerance"] == pytest.approx((6 * 0.5 + 0.25) / 7) == loc["keypoints"]
    assert s["curves_within_tolerance"] == pytest.approx((4 * 0.5 + 0.25) / 5) == loc["curves"]


def test_the_noise_control_is_summarised_like_the_model():
    n = summarise(_rows())["truth_noise"]
    assert n["plans"] == 4 and n["plans_within_tolerance"] == 0.5
    assert n["plan_errors"] == {"no_notch": 1}
    assert n["located_rate"]["G4"] == 0.5 and n["located_rate"]["P2"] == 0.75
    assert n["keypoints_within_tolerance"] == pytest.approx(0.75)
    assert n["curves_within_tolerance"] == pytest.approx((4 * 0.75 + 0.5) / 5)


def test_a_class_the_truth_lacks_is_left_out_of_its_mean_iou(truth_row):
    row, (truth, plan) = truth_row
    no_spine = {**truth, "spine": np.zeros_like(truth["spine"])}
    half = truth["spine"].copy()
    half[:, : half.shape[1] // 2] = False
    # a bundle whose truth has no spine, where the model draws one: IoU 0 by convention, but no evidence
    absent = score("no_spine", truth, no_spine, plan)
    assert absent["absent"] == ["spine"] and absent["iou"]["spine"] == 0.0
    partial = score("half", {**truth, "spine": half}, truth, plan)
    s = summarise([partial, absent])
    assert s["class_absent"] == {"carcass": 0, "ribs": 0, "spine": 1}
    assert s["iou"]["spine"] == pytest.approx(partial["iou"]["spine"]) and s["iou_min"]["spine"] == s["iou"]["spine"]
    assert s["iou"]["ribs"] == 1.0 and s["scenes"] == 2
