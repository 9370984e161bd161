"""The plan result JSON (BUNDLE.md, The result)."""

from __future__ import annotations

from typing import Any

from edge.errors import EdgeError
from edge.planner.types import Plan


def _r(x: float, nd: int) -> float:
    return round(float(x), nd)


def plan_to_json(plan: Plan, bundle_path: str, timing_ms: dict[str, float], model: dict[str, str] | None) -> dict[str, Any]:
    px = plan.pixel
    return {
        "ok": True,
        "bundle": bundle_path,
        "orientation": px.orientation.to_json(),
        "keypoints": {
            k: {"px": [_r(c, 2) for c in px.keypoints[k]], "base_mm": [_r(c, 2) for c in plan.keypoints_mm[k]]}
            for k in px.keypoints
        },
        "curves": {
            k: {"px": [[_r(u, 2), _r(v, 2)] for u, v in px.curves[k]],
                "base_mm": [[_r(c, 2) for c in p] for p in plan.curves_mm[k]]}
            for k in px.curves
        },
        "timing_ms": {k: _r(v, 2) for k, v in timing_ms.items()},
        "model": model,
    }


def error_to_json(err: EdgeError, bundle_path: str, timing_ms: dict[str, float], model: dict[str, str] | None) -> dict[str, Any]:
    return {
        "ok": False,
        "bundle": bundle_path,
        "error": err.to_json(),
        "timing_ms": {k: _r(v, 2) for k, v in timing_ms.items()},
        "model": model,
    }
