"""The shipped model on fixed scenes it never trained on: IoU floors, plans, and refusals."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from edge.bundle import read_bundle
from edge.errors import PlanError
from edge.planner import plan_bundle, plan_masks
from edge.segment.evaluate import compare_plans
from edge.segment.seeds import overlaps_reserved

# Regression floors under what the model card reports for this model (they flag
# a broken model or pipeline, not the last percent; the targets are in the card).
FLOOR = {"body": 0.95, "ribs": 0.78, "spine": 0.85}  # the project's generator, held-out seeds
# The spec samples come from another, independent generator: the model has
# never seen that look, and does worse there (models/README.md).
FLOOR_SAMPLES = {"body": 0.90, "ribs": 0.75, "spine": 0.40}
SCENE_SEEDS = (900_001, 900_002, 900_003, 900_004)
# Far looser than the 10 mm target (which this model does not reach): catches a
# mask that is misplaced or mis-scaled, not a few millimetres.
SANITY_KEYPOINT_MM = 150.0


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    return np.count_nonzero(a & b) / max(1, np.count_nonzero(a | b))


def test_seeds_are_held_out():
    assert overlaps_reserved(SCENE_SEEDS[0], len(SCENE_SEEDS)) is None


def test_masks_have_the_image_size_and_are_bool(segmenter, sample_bundles):
    img = cv2.imread(str(sample_bundles[0] / "color.png"))
    for size in ((1280, 720), (2048, 1536)):
        m = segmenter.segment(cv2.resize(img, size))
        assert set(m) == {"body", "ribs", "spine"}
        for v in m.values():
            assert v.dtype == bool and v.shape == (size[1], size[0])


def test_iou_floor_on_generated_scenes(segmenter):
    from edge.synth import generate_scene

    for seed in SCENE_SEEDS:
        b = generate_scene(seed, with_depth=False)
        m = segmenter.segment(b.color_bgr)
        for key, floor in FLOOR.items():
            got = _iou(m[key], b.truth[key])
            assert got >= floor, f"seed {seed}: {key} IoU {got:.3f} < {floor}"


def test_iou_floor_on_the_other_generators_samples(segmenter, sample_bundles):
    for p in sample_bundles:
        b = read_bundle(p)
        m = segmenter.segment(b.color_bgr)
        for key, floor in FLOOR_SAMPLES.items():
            got = _iou(m[key], b.truth[key])
            assert got >= floor, f"{p.name}: {key} IoU {got:.3f} < {floor}"


def test_model_masks_plan_near_the_truth_plan(segmenter):
    from edge.synth import generate_scene

    for seed in SCENE_SEEDS[:2]:
        b = generate_scene(seed, with_depth=True)
        ref = plan_bundle(b, {k: b.truth[k] for k in ("body", "ribs", "spine")})
        got = plan_bundle(b, segmenter.segment(b.color_bgr))
        kp, _ = compare_plans(got, ref)
        assert kp <= SANITY_KEYPOINT_MM, f"seed {seed}: key point {kp:.1f} mm off"


def _non_carcass_images(sample: np.ndarray) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(5)
    h, w = 720, 1280
    blank = np.full((h, w, 3), 200, np.uint8)
    noise = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    yy, xx = np.mgrid[0:h, 0:w]
    checker = np.where(((yy // 60) + (xx // 60)) % 2 == 0, 30, 220).astype(np.uint8)[..., None].repeat(3, 2)
    # The sample's own table with a red blob that has no bones: meat colour is not enough.
    blob = np.ascontiguousarray(sample[:, :, :]).copy()
    blob[:] = np.median(sample.reshape(-1, 3), axis=0).astype(np.uint8)
    cv2.ellipse(blob, (640, 360), (260, 110), 10, 0, 360, (40, 40, 170), -1)
    return {"blank": blank, "black": np.zeros((h, w, 3), np.uint8), "noise": noise, "checker": checker, "red_blob": blob}


def test_non_carcass_images_are_refused_by_the_planner(segmenter, sample_bundles):
    sample = cv2.imread(str(sample_bundles[0] / "color.png"))
    for name, img in _non_carcass_images(sample).items():
        m = segmenter.segment(img)
        with pytest.raises(PlanError) as err:
            plan_masks(m["body"], m["ribs"], m["spine"])
        assert err.value.code.startswith("region_") or err.value.code in {"notch_not_found", "degenerate_geometry"}, name
