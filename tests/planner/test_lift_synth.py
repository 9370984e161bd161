"""Lifting accuracy on the project's generator scenes: averaged noisy depth vs noise-free depth."""

from __future__ import annotations

import dataclasses

import numpy as np

from edge.planner import plan_bundle
from edge.synth import generate_scene

SEEDS = range(9100, 9106)  # outside the model's training range; fixed so the test is repeatable
PAPER_LOCATION_ERROR_MM = 1.3


def test_key_points_from_averaged_noisy_depth_are_within_the_papers_error_on_average():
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
    assert np.mean(errors) <= PAPER_LOCATION_ERROR_MM, f"mean {np.mean(errors):.2f} mm"
