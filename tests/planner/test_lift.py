"""Lifting to the robot base frame: geometry exactness, depth filling, the 20 % rule."""

from __future__ import annotations

import numpy as np
import pytest

from edge.bundle import CameraIntrinsics
from edge.errors import PlanError
from edge.geometry import backproject, invert_rigid, pixel_rays, project, rigid_transform, rotation_xyz, transform
from edge.planner import lift_plan, plan_masks
from edge.planner.lift import fill_along

from . import scenes

# Kinect-like 1280x720 colour camera with a visible rational distortion.
CAM = CameraIntrinsics(1280, 720, 613.77, 614.62, 639.19, 357.23,
                       (0.0766, -0.0571, -0.00037, 0.00049, 0.0117, 0.0213, -0.00985, 0.0036))
T_BASE_CAMERA = rigid_transform(rotation_xyz(np.pi + 0.012, 0.02, 0.01), np.array([1500.0, 860.0, 1070.0]))


def plane_depth(n_cam: np.ndarray, d: float) -> np.ndarray:
    """Depth (z) of the plane n·X = d for every pixel, by ray casting."""
    rays = pixel_rays(CAM)
    r = np.dstack([rays, np.ones(rays.shape[:2])])
    return d / (r @ n_cam)


def test_backproject_inverts_the_forward_rational_model():
    rng = np.random.default_rng(1)
    P = np.column_stack([rng.uniform(-700, 700, 500), rng.uniform(-400, 400, 500), rng.uniform(900, 1300, 500)])
    px = project(P, CAM)
    inside = (px[:, 0] >= 0) & (px[:, 0] < 1280) & (px[:, 1] >= 0) & (px[:, 1] < 720)
    back = backproject(px[inside], P[inside, 2], CAM)
    assert np.abs(back - P[inside]).max() < 0.01


def test_lifted_plane_points_are_within_half_a_millimetre():
    n = np.array([0.05, -0.08, 1.0])
    n /= np.linalg.norm(n)
    z = plane_depth(n, 1100.0)
    depth = np.rint(z).astype(np.uint16)  # depth.png is whole millimetres
    rng = np.random.default_rng(2)
    px = np.column_stack([rng.integers(0, 1280, 400), rng.integers(0, 720, 400)]).astype(float)
    truth_cam = backproject(px, z[px[:, 1].astype(int), px[:, 0].astype(int)], CAM)
    lifted = backproject(px, depth[px[:, 1].astype(int), px[:, 0].astype(int)], CAM)
    err = np.linalg.norm(transform(T_BASE_CAMERA, lifted) - transform(T_BASE_CAMERA, truth_cam), axis=1)
    # Only the whole-millimetre quantisation of depth.png remains: at most 0.5 mm along the
    # optical axis, i.e. 0.5 mm times the ray's length per unit z in 3D.
    ray_len = np.linalg.norm(truth_cam / truth_cam[:, 2:3], axis=1)
    assert np.all(np.abs(lifted[:, 2] - truth_cam[:, 2]) <= 0.5 + 1e-9)
    assert np.all(err <= 0.5 * ray_len + 1e-6) and err.mean() < 0.3


def test_plan_lifted_on_a_flat_table_lies_on_the_table():
    # Camera looking down at a table 1100 mm away: every lifted curve point is on the table plane.
    m = scenes.masks()
    n = np.array([0.0, 0.0, 1.0])
    depth = np.rint(plane_depth(n, 1100.0)).astype(np.uint16)
    plan = lift_plan(plan_masks(m["body"], m["ribs"], m["spine"]), depth, CAM, T_BASE_CAMERA, body=m["body"])
    table_in_base = transform(T_BASE_CAMERA, np.array([[0.0, 0.0, 1100.0]]))[0]
    normal_base = T_BASE_CAMERA[:3, :3] @ n
    for name, pts in plan.curves_mm.items():
        assert len(pts) == len(plan.pixel.curves[name])
        assert np.abs((pts - table_in_base) @ normal_base).max() < 0.01
    for name, p in plan.keypoints_mm.items():
        assert abs((p - table_in_base) @ normal_base) < 0.01, name


def test_fill_along_interpolates_by_length_and_holds_the_ends():
    px = np.column_stack([np.arange(11.0), np.zeros(11)])
    z = np.array([0, 0, 1000, 0, 0, 0, 1004, 0, 0, 1010, 0], dtype=float)
    filled, share = fill_along(z, px)
    assert filled[0] == filled[1] == 1000 and filled[-1] == 1010
    assert np.allclose(filled[3:6], [1001, 1002, 1003])
    assert abs(share - 7 / 10 + 0.05 * 2 * 0) < 0.11  # 7 of 11 points, ends own half a segment


def test_curve_with_more_than_a_fifth_without_depth_is_implausible():
    m = scenes.masks()
    depth = np.full((720, 1280), 1100, np.uint16)
    pixel = plan_masks(m["body"], m["ribs"], m["spine"])
    g1 = pixel.curves["G1"]
    # Blank the first 30 % of G1's length.
    seg = np.linalg.norm(np.diff(g1, axis=0), axis=1)
    s = np.concatenate([[0], np.cumsum(seg)])
    for u, v in g1[s <= 0.3 * s[-1]]:
        depth[int(np.floor(v + 0.5)), int(np.floor(u + 0.5))] = 0
    with pytest.raises(PlanError) as e:
        lift_plan(pixel, depth, CAM, T_BASE_CAMERA, body=m["body"])
    assert e.value.code == "depth_invalid" and "G1" in e.value.message


def test_small_gaps_are_filled_and_p5_reads_the_body_around_it():
    m = scenes.masks()
    depth = np.full((720, 1280), 1100, np.uint16)
    pixel = plan_masks(m["body"], m["ribs"], m["spine"])
    u5, v5 = (int(round(c)) for c in pixel.keypoints["P5"])
    depth[v5 - 3:v5 + 4, u5 - 3:u5 + 4] = 0  # a hole right at P5: the window grows past it
    g4 = pixel.curves["G4"]
    for u, v in g4[10:15]:
        depth[int(np.floor(v + 0.5)), int(np.floor(u + 0.5))] = 0
    plan = lift_plan(pixel, depth, CAM, T_BASE_CAMERA, body=m["body"])
    assert 0 < plan.invalid_depth_share["G4"] < 0.2
    cam_p5 = transform(invert_rigid(T_BASE_CAMERA), plan.keypoints_mm["P5"][None])[0]
    assert abs(cam_p5[2] - 1100) < 1e-6


def test_points_that_lift_to_nan_are_refused_not_returned():
    # a camera no bundle reader would pass (fx of 1e-300): the lift itself must not hand on NaN
    m = scenes.masks()
    depth = np.rint(plane_depth(np.array([0.0, 0.0, 1.0]), 1100.0)).astype(np.uint16)
    cam = CameraIntrinsics(1280, 720, 1e-300, 1e-300, 639.19, 357.23, (0.0,) * 8)
    with pytest.raises(PlanError) as e:
        lift_plan(plan_masks(m["body"], m["ribs"], m["spine"]), depth, cam, T_BASE_CAMERA, body=m["body"])
    assert e.value.code == "depth_invalid" and "not finite" in e.value.message


def test_masks_of_another_size_than_the_image_are_refused():
    """Their pixels are not the image's: points off it (padded masks), or a depth window cut short (cropped)."""
    m = scenes.masks()
    depth = np.rint(plane_depth(np.array([0.0, 0.0, 1.0]), 1100.0)).astype(np.uint16)
    padded = {k: np.pad(v, ((0, 300), (0, 200))) for k, v in m.items()}
    cropped = {k: v[:, :1100] for k, v in m.items()}
    for masks in (padded, cropped):
        with pytest.raises(PlanError) as e:
            lift_plan(plan_masks(masks["body"], masks["ribs"], masks["spine"]), depth, CAM, T_BASE_CAMERA,
                      body=masks["body"])
        assert e.value.code == "mask_shape_mismatch"


def test_p5_reads_the_carcass_not_the_table_beside_it():
    """The carcass's end gives no depth around P5, the table beside it does: P5 lifts from the body's own
    depth further out, never from the table's (before, only a depth equal on both was tested)."""
    m = scenes.masks()
    pixel = plan_masks(m["body"], m["ribs"], m["spine"])
    u5, v5 = (int(round(c)) for c in pixel.keypoints["P5"])
    depth = np.full((720, 1280), 1100, np.uint16)
    depth[m["body"]] = 1000  # the carcass stands 100 mm above the table
    near = np.zeros_like(m["body"])
    near[v5 - 40:v5 + 41, u5 - 40:u5 + 41] = True
    depth[near & m["body"]] = 0
    plan = lift_plan(pixel, depth, CAM, T_BASE_CAMERA, body=m["body"])
    assert transform(invert_rigid(T_BASE_CAMERA), plan.keypoints_mm["P5"][None])[0][2] == pytest.approx(1000.0)


def test_p5s_window_grows_to_its_full_size_and_takes_the_median():
    from edge.planner.lift import WINDOW_MAX_PX, window_depth

    body = np.ones((720, 1280), bool)
    depth = np.full((720, 1280), 1000, np.uint16)
    rng = np.random.default_rng(0)
    depth[rng.random(depth.shape) < 0.08] = 1400  # flying pixels: the median ignores them, a mean would not
    assert window_depth(depth, body, (640.0, 360.0)) == 1000.0
    hole = depth.copy()
    r = WINDOW_MAX_PX // 2 + 8  # past the last window but one
    hole[360 - r:360 + r + 1, 640 - r:640 + r + 1] = 0
    assert window_depth(hole, body, (640.0, 360.0)) == 1000.0  # found in the largest window


def test_the_share_without_depth_is_by_length_not_by_points():
    """Points 0.71 px apart along a diagonal chain, then 1 px apart along a ray: the share is of the length
    (a count of points would give 0.172 where the length gives 0.205, and accept a curve the rule refuses)."""
    diag = np.array([[i * 0.5, i * 0.5] for i in range(100)])  # 0.707 px steps
    ray = diag[-1] + np.array([[k, 0.0] for k in range(1, 101)])  # 1 px steps
    px = np.vstack([diag, ray])
    z = np.full(len(px), 1000.0)
    z[-36:] = 0
    seg = np.linalg.norm(np.diff(px, axis=0), axis=1)
    own = np.zeros(len(px))
    own[:-1] += seg / 2
    own[1:] += seg / 2
    _, share = fill_along(z, px)
    assert share == pytest.approx(own[-36:].sum() / seg.sum(), abs=1e-9)
