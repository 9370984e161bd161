"""Hand-eye calibration of a fixed camera and a 3-axis Cartesian robot by point registration.

The tool only translates, so AX = XB solvers (which need rotations between
poses) are degenerate. Instead: a marker carried by the tool is seen by the
camera at N robot positions; its point in camera coordinates ``q_i`` and in
base coordinates ``p_i + offset`` (robot position plus the marker's fixed
offset from the tool point) are registered with Kabsch/Umeyama (rigid, no
scale) inside RANSAC, giving ``T_base_camera``.

Pure functions on arrays; no I/O.

Fault codes (CalibrationError.code):
  too_few_positions    fewer usable positions than the minimum (6), before or after outlier rejection
  positions_collinear  the robot positions lie on a line (or at one point): rotation about it unobservable
  positions_coplanar   the positions lie in a plane: depth errors would be invisible in the residuals
  marker_not_found     a capture in which the checkerboard was not detected
  marker_depth_invalid the marker was found but too few of its corners had valid depth
  residual_too_high    the fit's RMS residual over the limit: a poor calibration, not written
  too_many_outliers    too few positions agree with the best fit (marker slipped, wrong positions file)
  positions_invalid    a positions file that cannot be read or does not match the captures
  capture_invalid      a capture folder that is not a readable frame bundle
  position_not_settled the robot position read from the MCU link kept changing (axes still moving)
  marker_offset_missing the marker's offset from the tool point was given neither in the file nor on the command line
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np

from edge.errors import EdgeError


class CalibrationError(EdgeError):
    """A calibration that was refused; nothing is written."""


@dataclass(frozen=True)
class Limits:
    min_positions: int = 6
    min_spread_mm: float = 25.0  # RMS extent along the 2nd (line) / 3rd (plane) principal axis
    inlier_mm: float = 3.0  # RANSAC: a position agrees when its residual is under this
    max_rms_mm: float = 1.5  # refuse a fit whose inlier RMS residual is over this
    min_inlier_fraction: float = 0.75


@dataclass(frozen=True)
class HandEyeFit:
    T_base_camera: np.ndarray  # (4, 4) camera mm -> base mm
    residuals_mm: np.ndarray  # (N,) |T q_i - (p_i + offset)| for every position, inlier or not
    inliers: np.ndarray  # (N,) bool
    rms_mm: float  # over the inliers
    spread_mm: tuple[float, float, float]  # principal RMS extents of the robot positions
    limits: Limits = field(default_factory=Limits)

    @property
    def max_mm(self) -> float:
        return float(self.residuals_mm[self.inliers].max())


def kabsch(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Rigid T (4x4) minimising sum |R src_i + t - dst_i|^2 (Umeyama without scale)."""
    src, dst = np.asarray(src, float).reshape(-1, 3), np.asarray(dst, float).reshape(-1, 3)
    cs, cd = src.mean(axis=0), dst.mean(axis=0)
    H = (src - cs).T @ (dst - cd)
    U, _, Vt = np.linalg.svd(H)
    # the sign fix keeps a proper rotation when the best orthogonal fit is a reflection
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0])
    R = Vt.T @ D @ U.T
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = cd - R @ cs
    return T


def residuals(T: np.ndarray, src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    return np.linalg.norm(src @ T[:3, :3].T + T[:3, 3] - dst, axis=1)


def principal_spread_mm(points: np.ndarray) -> tuple[float, float, float]:
    """RMS extent of the points along their three principal axes, largest first."""
    p = np.asarray(points, float).reshape(-1, 3)
    if len(p) < 2:
        return (0.0, 0.0, 0.0)
    s = np.linalg.svd(p - p.mean(axis=0), compute_uv=False) / np.sqrt(len(p))
    s = np.pad(s, (0, 3 - len(s)))
    return float(s[0]), float(s[1]), float(s[2])


def check_positions(robot_mm: np.ndarray, limits: Limits = Limits(), what: str = "positions") -> tuple[float, float, float]:
    """Refuse too few, collinear or coplanar robot positions; returns their principal spread."""
    n = len(robot_mm)
    if n < limits.min_positions:
        raise CalibrationError("too_few_positions", f"{n} {what}, at least {limits.min_positions} are needed")
    spread = principal_spread_mm(robot_mm)
    if spread[1] < limits.min_spread_mm:
        raise CalibrationError(
            "positions_collinear",
            f"the {what} lie on a line (spread {spread[0]:.1f} / {spread[1]:.1f} / {spread[2]:.1f} mm RMS, "
            f"need {limits.min_spread_mm:g} mm across it): the rotation about that line cannot be measured")
    if spread[2] < limits.min_spread_mm:
        raise CalibrationError(
            "positions_coplanar",
            f"the {what} lie in a plane (spread {spread[0]:.1f} / {spread[1]:.1f} / {spread[2]:.1f} mm RMS, "
            f"need {limits.min_spread_mm:g} mm out of it): move the marker to several heights")
    return spread


RANSAC_TRIPLES = 600


def _ransac_inliers(src: np.ndarray, dst: np.ndarray, inlier_mm: float, rng: np.random.Generator) -> np.ndarray:
    n = len(src)
    triples = list(itertools.combinations(range(n), 3))
    if len(triples) > RANSAC_TRIPLES:  # 17 positions or more: that many distinct triples, drawn
        triples = [triples[i] for i in rng.choice(len(triples), RANSAC_TRIPLES, replace=False)]
    best, best_key = np.ones(n, bool), (-1, 0.0)
    for tri in triples:
        idx = list(tri)
        # a nearly collinear triple fixes no rotation; skip it
        if principal_spread_mm(dst[idx])[1] < 5.0:
            continue
        res = residuals(kabsch(src[idx], dst[idx]), src, dst)
        ok = res < inlier_mm
        key = (int(ok.sum()), -float(np.minimum(res, inlier_mm).sum()))
        if key > best_key:
            best, best_key = ok, key
    return best


def fit_handeye(marker_cam_mm: np.ndarray, robot_mm: np.ndarray, marker_offset_mm,
                limits: Limits = Limits(), rng: np.random.Generator | None = None) -> HandEyeFit:
    """Register marker points seen by the camera (N,3) with robot positions (N,3).

    ``marker_offset_mm`` is the marker point's fixed offset from the tool point
    in the base frame (the tool does not rotate, so it is the same at every
    position). Raises CalibrationError for degenerate or poor data.
    """
    q = np.asarray(marker_cam_mm, float).reshape(-1, 3)
    p = np.asarray(robot_mm, float).reshape(-1, 3)
    if len(q) != len(p):
        raise CalibrationError("positions_invalid", f"{len(q)} marker points but {len(p)} robot positions")
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(p))):
        raise CalibrationError("positions_invalid", "marker points and positions must be finite numbers")
    rng = rng if rng is not None else np.random.default_rng(0)
    dst = p + np.asarray(marker_offset_mm, float).reshape(3)
    spread = check_positions(p, limits)

    inl = _ransac_inliers(q, dst, limits.inlier_mm, rng)
    for _ in range(3):  # refit on the consensus, then let the refit re-classify
        if inl.sum() < 3:
            break
        T = kabsch(q[inl], dst[inl])
        new = residuals(T, q, dst) < limits.inlier_mm
        if np.array_equal(new, inl):
            break
        inl = new
    n_in = int(inl.sum())
    if n_in < limits.min_inlier_fraction * len(q) or n_in < 3:
        raise CalibrationError(
            "too_many_outliers",
            f"only {n_in} of {len(q)} positions agree within {limits.inlier_mm:g} mm: "
            f"check that the marker is fixed to the tool and the positions file matches the captures")
    check_positions(p[inl], limits, what="positions that agree with the fit")
    T = kabsch(q[inl], dst[inl])
    res = residuals(T, q, dst)
    rms = float(np.sqrt(np.mean(res[inl] ** 2)))
    if rms > limits.max_rms_mm:
        raise CalibrationError(
            "residual_too_high",
            f"RMS residual {rms:.2f} mm over the {limits.max_rms_mm:g} mm limit (max {res[inl].max():.2f} mm): "
            f"check the depth, the marker offset and the positions")
    return HandEyeFit(T, res, inl, rms, spread, limits)


def marker_offset_from_touches(T_base_camera_marker: np.ndarray, feature_cam_mm: np.ndarray,
                               touch_robot_mm: np.ndarray) -> tuple[np.ndarray, float]:
    """Measure the marker offset once by touching off, after a calibration with offset 0.

    With translation-only moves the offset is indistinguishable from the
    camera's translation, so a calibration run with offset 0 gives
    ``T_base_camera_marker`` = the true transform shifted by -offset. Jog the
    tool point onto K >= 1 features the camera sees (e.g. corners of a board
    lying on the table) and read the robot positions: each touch gives
    offset = p_touch - T_marker q_feature. Returns the mean and the RMS
    spread of the K estimates (a large spread means a bad touch).
    """
    q = np.asarray(feature_cam_mm, float).reshape(-1, 3)
    p = np.asarray(touch_robot_mm, float).reshape(-1, 3)
    if len(q) != len(p) or len(q) == 0:
        raise CalibrationError("positions_invalid", f"{len(q)} features but {len(p)} touches")
    est = p - (q @ T_base_camera_marker[:3, :3].T + T_base_camera_marker[:3, 3])
    mean = est.mean(axis=0)
    return mean, float(np.sqrt(np.mean(np.sum((est - mean) ** 2, axis=1))))


def with_offset(T_base_camera_marker: np.ndarray, marker_offset_mm) -> np.ndarray:
    """The calibration with the marker offset applied (offset enters as a pure translation)."""
    T = np.array(T_base_camera_marker, float)
    T[:3, 3] += np.asarray(marker_offset_mm, float).reshape(3)
    return T


def rotation_error_deg(R_a: np.ndarray, R_b: np.ndarray) -> float:
    c = (np.trace(R_a[:3, :3].T @ R_b[:3, :3]) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))
