"""Renderer and marker: the noise model does what it states; detection and lifting are accurate."""

from __future__ import annotations

import numpy as np
import pytest

from edge.calib.handeye import CalibrationError
from edge.calib.marker import Checkerboard, as_points, detect_corners, fit_board, lift_corners, observe_marker
from edge.calib.render import ColourNoise, DepthNoise, render
from edge.calib.synthetic import CALIBRATION_BOARD, KINECT_720P
from edge.camera.averaging import average_depth
from edge.geometry import project, rigid_transform, rotation_xyz, transform

CAM = KINECT_720P
# the table 1250 mm away, facing the camera; the board 1100 mm away, a little tilted
T_CAM_TABLE = rigid_transform(np.diag([1.0, -1.0, -1.0]), np.array([0.0, 0.0, 1250.0]))
T_CAM_BOARD = rigid_transform(np.diag([1.0, -1.0, -1.0]) @ rotation_xyz(0.03, -0.02, 0.3), np.array([40.0, -30.0, 1100.0]))
CLEAN_DEPTH = DepthNoise(sigma_at_max_mm=0.0, dropout=0.0, scale=0.0, offset_mm=0.0)
CLEAN_COLOUR = ColourNoise(read_sigma=0.0, shot_gain=0.0, jpeg_quality=100)


@pytest.fixture(scope="module")
def noisy():
    return render(CAM, CALIBRATION_BOARD, T_CAM_BOARD, T_CAM_TABLE, np.random.default_rng(0), frames=10)


@pytest.fixture(scope="module")
def clean():
    return render(CAM, CALIBRATION_BOARD, T_CAM_BOARD, T_CAM_TABLE, np.random.default_rng(0), 1, CLEAN_DEPTH, CLEAN_COLOUR)


def true_corners_px():
    return project(transform(T_CAM_BOARD, CALIBRATION_BOARD.corners_mm()), CAM)


def test_clean_depth_is_the_plane_and_colour_shows_the_board(clean):
    v, u = 360, 640  # the principal ray meets the board near the image centre
    n, t = T_CAM_BOARD[:3, 2], T_CAM_BOARD[:3, 3]
    ray = np.array([*((np.array([u, v]) - [CAM.cx, CAM.cy]) / [CAM.fx, CAM.fy]), 1.0])
    assert clean.depth_true_mm[v, u] == pytest.approx((n @ t) / (n @ ray), abs=0.5)
    assert abs(int(clean.depth_frames_mm[0, 5, 5]) - 1250) <= 40  # table at the image corner
    gray = clean.color_bgr.mean(axis=2)
    assert gray.max() > 180 and gray.min() < 40


def test_noise_model_random_part_averages_away_systematic_part_stays(noisy):
    dn = DepthNoise()
    z = noisy.depth_true_mm
    frames = noisy.depth_frames_mm.astype(float)
    white = (noisy.color_bgr.mean(axis=2) > 150) & (np.abs(z - 1100) < 30)
    valid = np.all(frames > 0, axis=0) & white
    systematic = z * (1 + dn.scale) + dn.offset_mm
    err = frames[:, valid] - systematic[valid]
    # per-frame sigma is the stated one (correlated 2x2 blocks do not change the per-pixel sigma)
    assert err.std() == pytest.approx(dn.sigma_mm(1100.0), rel=0.1)
    avg = average_depth(noisy.depth_frames_mm).astype(float)
    avg_err = avg[valid] - systematic[valid]
    assert avg_err.std() == pytest.approx(dn.sigma_mm(1100.0) / np.sqrt(10), rel=0.15)
    # the mean error is the systematic part, which averaging keeps
    assert (avg[valid] - z[valid]).mean() == pytest.approx(dn.offset_mm + dn.scale * 1100, abs=0.3)
    assert (frames == 0).mean() == pytest.approx(dn.dropout, abs=0.002)
    text = dn.describe()
    assert "17 mm" in text and "systematic" in text and "0.001" in text


def test_detection_is_subpixel_on_noisy_captures(noisy):
    px = detect_corners(noisy.color_bgr, CALIBRATION_BOARD)
    assert px is not None and px.shape == (35, 2)
    d = np.linalg.norm(px[:, None] - true_corners_px()[None], axis=2).min(axis=1)
    assert d.max() < 0.35 and d.mean() < 0.2


def test_as_points_accepts_opencv4_and_5_layouts():
    a = np.arange(10, dtype=np.float32).reshape(5, 2)
    assert np.array_equal(as_points(a), as_points(a.reshape(5, 1, 2)))
    assert as_points(a.reshape(5, 1, 2)).shape == (5, 2)
    with pytest.raises(ValueError):
        as_points(np.zeros((5, 3)))


def test_lifting_reads_the_plane_not_the_noisy_pixel(noisy):
    depth = average_depth(noisy.depth_frames_mm)
    truth = transform(T_CAM_BOARD, CALIBRATION_BOARD.corners_mm())
    lifted = lift_corners(true_corners_px(), depth, CAM)
    dn = DepthNoise()
    # remove the systematic part: what is left is the random part after averaging and the plane fit
    err_z = lifted[:, 2] - truth[:, 2] * (1 + dn.scale) - dn.offset_mm
    assert np.abs(err_z).mean() < 0.5
    assert np.abs(err_z).mean() < 0.5 * dn.sigma_mm(1100) / np.sqrt(10)
    T, rms = fit_board(lifted, CALIBRATION_BOARD)
    assert rms < 0.8


def test_lifting_falls_back_to_the_median_and_gives_up_on_holes():
    depth = np.zeros((CAM.height, CAM.width), np.uint16)
    depth[100:103, 100:103] = 1000  # 9 valid pixels: too few for a plane, enough for a median
    pts = lift_corners(np.array([[101.0, 101.0], [600.0, 300.0]]), depth, CAM)
    assert pts[0, 2] == pytest.approx(1000.0)
    assert np.all(np.isnan(pts[1]))


def test_fit_board_is_indifferent_to_the_corner_order():
    b = Checkerboard(7, 5, 30.0)
    pts = transform(T_CAM_BOARD, b.corners_mm()).reshape(5, 7, 3)
    for order in (pts, pts[::-1], pts[:, ::-1], pts[::-1, ::-1]):
        T, rms = fit_board(order.reshape(-1, 3), b)
        assert rms < 1e-6
        assert np.allclose(T[:3, 3], T_CAM_BOARD[:3, 3])


def test_marker_not_found_is_refused_with_the_capture_name(clean):
    blank = np.full_like(clean.color_bgr, 90)
    with pytest.raises(CalibrationError) as e:
        observe_marker(blank, clean.depth_frames_mm[0], CAM, CALIBRATION_BOARD, name="capture_07")
    assert e.value.code == "marker_not_found" and "capture_07" in e.value.message


def test_marker_without_depth_is_refused(clean):
    with pytest.raises(CalibrationError) as e:
        observe_marker(clean.color_bgr, np.zeros_like(clean.depth_frames_mm[0]), CAM, CALIBRATION_BOARD)
    assert e.value.code == "marker_depth_invalid"
