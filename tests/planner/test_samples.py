"""Conformance with the independent implementation's expected.json on the spec samples."""

from __future__ import annotations

import json

import pytest

from edge.bundle import read_bundle
from edge.planner import plan_bundle

from .conformance import CURVE_TOL_PX, POINT_TOL_PX, compare


def test_every_sample_agrees_within_the_spec_tolerances(sample_bundles):
    assert sample_bundles, "no samples"
    for folder in sample_bundles:
        expected = json.loads((folder / "expected.json").read_text())
        bundle = read_bundle(folder)
        plan = plan_bundle(bundle, bundle.truth)
        assert plan.pixel.orientation.to_json() == expected["orientation"], folder.name
        dist = compare(plan.pixel, expected)
        for k, d in dist.items():
            tol = POINT_TOL_PX if k.startswith("P") else CURVE_TOL_PX
            assert d <= tol, f"{folder.name} {k}: {d:.2f} px"


def test_samples_lift_close_to_the_expected_base_frame_points(sample_bundles):
    import numpy as np

    for folder in sample_bundles:
        expected = json.loads((folder / "expected.json").read_text())
        bundle = read_bundle(folder)
        plan = plan_bundle(bundle, bundle.truth)
        for k, v in expected["keypoints"].items():
            # 1 px of the independent implementation's freedom is ~2 mm at 1 m; depth differs by <= 1 mm.
            assert np.linalg.norm(plan.keypoints_mm[k] - v["base_mm"]) < 3.0, (folder.name, k)
