"""The cutting-curve planner (docs/spec/CUTTING.md): pure functions, arrays in, frozen dataclasses out.

Fault codes (PlanError.code), all meaning "never cut this carcass":
  mask_shape_mismatch   masks are not 2-D or not of one size
  region_missing        body, ribs or spine absent
  region_too_small      ribs or spine under 2 % of the body
  region_outside_body   more than 10 % of ribs or spine outside the body
  carcass_across_table  the spine's principal axis more than 45° from the table's direction (u)
  no_notch              no column in the hind-leg notch window
  degenerate_geometry   a region's contour without length or extent along the carcass
  depth_invalid         over 20 % of a curve's length without depth, or a key point without depth nearby
"""

from __future__ import annotations

import numpy as np

from edge.bundle import FrameBundle
from edge.planner.lift import lift_plan
from edge.planner.plan import plan_masks
from edge.planner.types import CURVES, KEYPOINTS, PIECE_OF_CURVE, Orientation, PixelPlan, Plan

__all__ = ["plan_masks", "lift_plan", "plan_bundle", "PixelPlan", "Plan", "Orientation",
           "KEYPOINTS", "CURVES", "PIECE_OF_CURVE"]


def plan_bundle(bundle: FrameBundle, masks: dict[str, np.ndarray]) -> Plan:
    """Plan from masks {'body','ribs','spine'} and lift with the bundle's depth, intrinsics and hand-eye."""
    pixel = plan_masks(masks["body"], masks["ribs"], masks["spine"])
    return lift_plan(pixel, bundle.depth_mm, bundle.camera, bundle.T_base_camera, body=np.asarray(masks["body"]) != 0)
