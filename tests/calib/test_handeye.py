"""The pure fit: registration, RANSAC and the refusals, on arrays with known truth."""

from __future__ import annotations

import numpy as np
import pytest

from edge.calib.handeye import (CalibrationError, Limits, check_positions, fit_handeye, kabsch,
                                marker_offset_from_touches, residuals, rotation_error_deg, with_offset)
from edge.errors import EdgeError
from edge.geometry import invert_rigid, rigid_transform, rotation_xyz, transform

T_TRUE = rigid_transform(rotation_xyz(np.radians(178.6), np.radians(1.2), np.radians(-3.5)), np.array([612.0, 388.0, 1251.0]))
OFFSET = np.array([14.0, -22.0, -118.0])


def scene(robot: np.ndarray, noise_mm: float = 0.0, seed: int = 0) -> np.ndarray:
    """Marker points in camera mm for robot positions, as a perfect (or noisy) camera sees them."""
    rng = np.random.default_rng(seed)
    cam = transform(invert_rigid(T_TRUE), robot + OFFSET)
    return cam + rng.normal(0.0, noise_mm, cam.shape)


def spread_positions(n: int = 10, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(200, 1000, n), rng.uniform(150, 600, n), rng.uniform(150, 420, n)])


def test_kabsch_recovers_a_rigid_transform_and_never_a_reflection():
    rng = np.random.default_rng(3)
    src = rng.uniform(-300, 300, (20, 3))
    T = kabsch(src, transform(T_TRUE, src))
    assert np.allclose(T, T_TRUE, atol=1e-9)
    # points mirrored: the best orthogonal fit is a reflection; kabsch must still return a rotation
    mirrored = src * np.array([1.0, 1.0, -1.0])
    T_m = kabsch(src, mirrored)
    assert np.linalg.det(T_m[:3, :3]) == pytest.approx(1.0)


def test_fit_recovers_truth_from_noisy_points():
    robot = spread_positions(12)
    fit = fit_handeye(scene(robot, noise_mm=0.2), robot, OFFSET)
    assert np.linalg.norm(fit.T_base_camera[:3, 3] - T_TRUE[:3, 3]) < 0.3
    assert rotation_error_deg(fit.T_base_camera, T_TRUE) < 0.05
    assert fit.inliers.all() and 0.1 < fit.rms_mm < 0.5
    assert fit.residuals_mm.shape == (12,)


def test_ransac_rejects_an_outlier_and_names_it():
    robot = spread_positions(12)
    cam = scene(robot, noise_mm=0.1)
    cam[4] += [0.0, 15.0, 0.0]  # a capture whose marker slipped
    fit = fit_handeye(cam, robot, OFFSET)
    assert not fit.inliers[4] and fit.inliers.sum() == 11
    assert fit.residuals_mm[4] > 10.0
    assert np.linalg.norm(fit.T_base_camera[:3, 3] - T_TRUE[:3, 3]) < 0.3


def test_too_many_outliers_refused():
    robot = spread_positions(10)
    cam = scene(robot, noise_mm=0.1)
    cam[:4] += np.random.default_rng(5).uniform(-40, 40, (4, 3))
    with pytest.raises(CalibrationError) as e:
        fit_handeye(cam, robot, OFFSET)
    assert e.value.code == "too_many_outliers"


def test_too_few_positions_refused():
    robot = spread_positions(5)
    with pytest.raises(CalibrationError) as e:
        fit_handeye(scene(robot), robot, OFFSET)
    assert e.value.code == "too_few_positions" and "at least 6" in e.value.message
    assert isinstance(e.value, EdgeError)


def test_positions_on_a_line_refused():
    s = np.linspace(0, 600, 10)[:, None]
    robot = np.array([300.0, 200.0, 200.0]) + s * np.array([0.8, 0.6, 0.0]) + np.random.default_rng(1).normal(0, 2, (10, 3))
    with pytest.raises(CalibrationError) as e:
        fit_handeye(scene(robot), robot, OFFSET)
    assert e.value.code == "positions_collinear" and "line" in e.value.message


def test_positions_in_a_plane_refused_even_a_tilted_one():
    rng = np.random.default_rng(2)
    uv = rng.uniform(-300, 300, (10, 2))
    e1, e2 = np.array([1.0, 0.0, 0.3]), np.array([0.0, 1.0, -0.2])
    robot = np.array([600.0, 400.0, 250.0]) + uv[:, :1] * e1 + uv[:, 1:] * e2
    with pytest.raises(CalibrationError) as e:
        fit_handeye(scene(robot), robot, OFFSET)
    assert e.value.code == "positions_coplanar" and "plane" in e.value.message


def test_positions_in_a_plane_once_the_outliers_are_dropped_are_refused():
    """Three positions at other heights are the outliers: the nine that agree lie in one plane, which fixes no
    rotation about it (CALIBRATION.md: before or after RANSAC; the check after it was untested)."""
    rng = np.random.default_rng(2)
    plane = np.column_stack([rng.uniform(200, 1000, 9), rng.uniform(150, 600, 9), np.full(9, 300.0)])
    off = np.column_stack([rng.uniform(200, 1000, 3), rng.uniform(150, 600, 3), [150.0, 420.0, 200.0]])
    p = np.vstack([plane, off])
    q = p.copy()
    q[9:] += [40.0, -30.0, 25.0]
    with pytest.raises(CalibrationError) as e:
        fit_handeye(q, p, np.zeros(3))
    assert e.value.code == "positions_coplanar"


def test_poor_fit_refused_with_its_residual():
    robot = spread_positions(12)
    with pytest.raises(CalibrationError) as e:
        fit_handeye(scene(robot, noise_mm=1.5), robot, OFFSET, Limits(inlier_mm=10.0))
    assert e.value.code == "residual_too_high" and "mm" in e.value.message


def test_mismatched_counts_refused():
    robot = spread_positions(8)
    with pytest.raises(CalibrationError) as e:
        fit_handeye(scene(robot)[:7], robot, OFFSET)
    assert e.value.code == "positions_invalid"


def test_limits_are_honoured():
    robot = spread_positions(7)
    check_positions(robot)
    with pytest.raises(CalibrationError):
        check_positions(robot, Limits(min_positions=8))


def test_offset_is_a_pure_translation_and_touching_off_measures_it():
    robot = spread_positions(10)
    cam = scene(robot, noise_mm=0.05)
    fit0 = fit_handeye(cam, robot, np.zeros(3))  # offset unknown: fit relative to the marker
    # same rotation, translation off by exactly the offset
    assert rotation_error_deg(fit0.T_base_camera, T_TRUE) < 0.02
    assert np.allclose(fit0.T_base_camera[:3, 3], T_TRUE[:3, 3] - OFFSET, atol=0.2)
    # touch the tool point onto 4 table features the camera sees
    features_base = np.array([[500.0, 300.0, 0.0], [700.0, 300.0, 0.0], [700.0, 500.0, 0.0], [500.0, 500.0, 0.0]])
    features_cam = transform(invert_rigid(T_TRUE), features_base)
    touches = features_base + np.random.default_rng(4).normal(0, 0.1, features_base.shape)
    offset, spread = marker_offset_from_touches(fit0.T_base_camera, features_cam, touches)
    assert np.allclose(offset, OFFSET, atol=0.3) and spread < 0.5
    T = with_offset(fit0.T_base_camera, offset)
    assert np.abs(residuals(T, cam, robot + OFFSET)).max() < 0.5
