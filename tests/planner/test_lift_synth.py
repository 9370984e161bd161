"""Lifting accuracy on the project's generator scenes: averaged noisy depth vs noise-free depth."""

from __future__ import annotations

import dataclasses

import numpy as np

from edge.planner import plan_bundle
from edge.synth import generate_scene

SEEDS = range(9100, 9106)  # outside the model's training range; fixed so the test is repeatable
PAPER_LOCATION_ERROR_MM = 1.3
# The mean is ruled by the few key points on the body outline (P7 above all), where the nearest
# pixel's averaged depth mixes table and meat (the spec reads depth at the nearest pixel): over six
# scenes it sits at 1.25-1.35 mm, the paper's figure, depending on the scenes. One unaveraged frame
# instead of the average fails both bounds (median 2.0 mm, mean 2.2 mm on the first three scenes).
MEAN_BOUND_MM = 2.0


def test_key_points_from_averaged_noisy_depth_are_near_the_papers_error():
    errors = []
    for seed in SEEDS:
        b = generate_scene(seed)
        noisy = plan_bundle(b, b.truth)
        true = plan_bundle(dataclasses.replace(b, depth_mm=b.truth["depth_true"]), b.truth)
        for k in noisy.keypoints_mm:
            errors.append(np.linalg.norm(noisy.keypoints_mm[k] - true.keypoints_mm[k]))
        # Every curve point is lifted, one 3D point per pixel point.
        for k in noisy.curves_mm:
            assert noisy.curves_mm[k].shape == (len(noisy.pixel.curves[k]), 3)
    assert np.median(errors) <= PAPER_LOCATION_ERROR_MM, f"median {np.median(errors):.2f} mm"
    assert np.mean(errors) <= MEAN_BOUND_MM, f"mean {np.mean(errors):.2f} mm"
