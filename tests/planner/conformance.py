"""Comparison in the spec's way: key points by distance, curves by symmetric Hausdorff."""

from __future__ import annotations

import numpy as np

from edge.segment.evaluate import hausdorff  # the symmetric Hausdorff the model evaluation uses

POINT_TOL_PX = 1.5
CURVE_TOL_PX = 2.0


def compare(plan, expected: dict) -> dict[str, float]:
    """Distance of each key point and curve of a PixelPlan to an expected.json."""
    out = {}
    for k, v in expected["keypoints"].items():
        out[k] = float(np.hypot(*(np.asarray(plan.keypoints[k]) - v["px"])))
    for k, v in expected["curves"].items():
        out[k] = hausdorff(plan.curves[k], v["px"])
    return out
