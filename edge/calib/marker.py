"""The checkerboard marker: detection in the colour image and lifting to 3D with the depth.

Detection: ``cv2.findChessboardCorners`` then ``cv2.cornerSubPix``. OpenCV 5
returns corners as (N, 2) where 4.x returned (N, 1, 2); both are accepted.

Lifting: the depth at a corner pixel is the worst place to read it (it sits
on a black/white edge, where ToF depth is noisiest), so each corner's depth
comes from a plane fitted in 3D to the valid depth pixels of a small window
around it (robust: one refit without the points beyond 3 MADs), intersected
with the corner's own ray. A window with too few valid pixels for a plane
falls back to their median depth; one with almost none leaves the corner
unlifted. The board is planar, so the plane model is exact, not a smoothing.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from edge.bundle import CameraIntrinsics
from edge.geometry import backproject, pixel_rays, undistort_pixels

from .handeye import CalibrationError, kabsch, residuals

_SUBPIX = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-3)
_FIND_FLAGS = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_FAST_CHECK


@dataclass(frozen=True)
class Checkerboard:
    """``cols`` x ``rows`` inner corners, squares of ``square_mm``, a white margin round the squares.

    Board frame: origin at the centre of the inner-corner grid, x along the
    columns, y along the rows, z out of the printed face.
    """

    cols: int = 7
    rows: int = 5
    square_mm: float = 30.0
    margin_mm: float = 20.0

    @property
    def pattern_size(self) -> tuple[int, int]:
        return self.cols, self.rows

    def corners_mm(self) -> np.ndarray:
        """Inner corners (cols*rows, 3) in the board frame, row by row."""
        x = (np.arange(self.cols) - (self.cols - 1) / 2) * self.square_mm
        y = (np.arange(self.rows) - (self.rows - 1) / 2) * self.square_mm
        gx, gy = np.meshgrid(x, y)
        return np.column_stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)])


@dataclass(frozen=True)
class MarkerObservation:
    corners_px: np.ndarray  # (N, 2)
    corners_cam_mm: np.ndarray  # (N, 3), NaN where not lifted
    centre_cam_mm: np.ndarray  # (3,) the inner-corner grid's centre in camera mm
    board_fit_rms_mm: float  # how well the lifted corners fit the board's known geometry


def detect_corners(color_bgr: np.ndarray, board: Checkerboard) -> np.ndarray | None:
    """Inner corners (N, 2) in pixels with sub-pixel refinement, or None when not found."""
    gray = cv2.cvtColor(color_bgr, cv2.COLOR_BGR2GRAY) if color_bgr.ndim == 3 else color_bgr
    found, corners = cv2.findChessboardCorners(gray, board.pattern_size, flags=_FIND_FLAGS)
    if not found or corners is None or np.asarray(corners).size != 2 * board.cols * board.rows:
        return None
    # cornerSubPix takes either layout; give it the 4.x one, which both versions accept
    refined = cv2.cornerSubPix(gray, as_points(corners).astype(np.float32).reshape(-1, 1, 2), (5, 5), (-1, -1), _SUBPIX)
    return as_points(refined)


def as_points(corners) -> np.ndarray:
    """OpenCV corner arrays, (N, 1, 2) in 4.x or (N, 2) in 5.x -> (N, 2) float64."""
    a = np.asarray(corners, dtype=np.float64)
    if a.ndim not in (2, 3) or a.shape[-1] != 2 or (a.ndim == 3 and a.shape[1] != 1):
        raise ValueError(f"not an OpenCV corner array: shape {a.shape}")
    return np.ascontiguousarray(a.reshape(-1, 2))


@lru_cache(maxsize=4)
def _rays(cam: CameraIntrinsics) -> np.ndarray:
    return pixel_rays(cam)


def lift_corners(corners_px: np.ndarray, depth_mm: np.ndarray, cam: CameraIntrinsics,
                 window_px: int = 6, min_plane_px: int = 12, min_median_px: int = 3) -> np.ndarray:
    """Corners (N, 2) -> camera points (N, 3); NaN rows where the depth is missing."""
    px = np.asarray(corners_px, float).reshape(-1, 2)
    rays = _rays(cam)
    own = undistort_pixels(px, cam)
    h, w = depth_mm.shape
    out = np.full((len(px), 3), np.nan)
    for k, (u, v) in enumerate(px):
        iu, iv = int(round(u)), int(round(v))
        u0, u1, v0, v1 = max(iu - window_px, 0), min(iu + window_px + 1, w), max(iv - window_px, 0), min(iv + window_px + 1, h)
        if u0 >= u1 or v0 >= v1:
            continue
        z = depth_mm[v0:v1, u0:u1].astype(np.float64).ravel()
        ok = z > 0
        ray = np.append(own[k], 1.0)
        if ok.sum() >= min_plane_px:
            r = rays[v0:v1, u0:u1].reshape(-1, 2)[ok]
            pts = np.column_stack([r * z[ok, None], z[ok]])
            hit = _plane_hit(pts, ray)
            if hit is not None:
                out[k] = hit
                continue
        if ok.sum() >= min_median_px:
            out[k] = backproject(px[k:k + 1], np.array([np.median(z[ok])]), cam)[0]
    return out


def _plane_hit(pts: np.ndarray, ray: np.ndarray) -> np.ndarray | None:
    """Fit a plane to pts (robustly) and intersect the ray through the camera centre with it."""
    keep = np.ones(len(pts), bool)
    for _ in range(2):
        c = pts[keep].mean(axis=0)
        n = np.linalg.svd(pts[keep] - c, full_matrices=False)[2][2]
        d = (pts - c) @ n
        mad = 1.4826 * np.median(np.abs(d[keep]))
        new = np.abs(d) <= max(3.0 * mad, 1.0)
        if new.sum() < 3 or np.array_equal(new, keep):
            break
        keep = new
    denom = n @ ray
    if abs(denom) < 0.2:  # grazing view: the plane says little about this ray
        return None
    return ray * ((n @ c) / denom)


def fit_board(corners_cam_mm: np.ndarray, board: Checkerboard) -> tuple[np.ndarray, float]:
    """Best rigid placement of the board's known grid on the lifted corners: (T_cam_board, RMS mm).

    findChessboardCorners may list the grid from any of its corners; the grid
    is symmetric under those flips, so the best of the four orders is kept.
    NaN rows (unlifted corners) are left out.
    """
    model = board.corners_mm().reshape(board.rows, board.cols, 3)
    ok = np.all(np.isfinite(corners_cam_mm), axis=1)
    if ok.sum() < 3:
        return np.eye(4), float("inf")
    best = (np.eye(4), float("inf"))
    for flip_r, flip_c in ((False, False), (True, False), (False, True), (True, True)):
        m = model[::-1] if flip_r else model
        m = (m[:, ::-1] if flip_c else m).reshape(-1, 3)
        T = kabsch(m[ok], corners_cam_mm[ok])
        rms = float(np.sqrt(np.mean(residuals(T, m[ok], corners_cam_mm[ok]) ** 2)))
        if rms < best[1]:
            best = (T, rms)
    return best


def observe_marker(color_bgr: np.ndarray, depth_mm: np.ndarray, cam: CameraIntrinsics, board: Checkerboard,
                   name: str = "capture", min_lifted_fraction: float = 0.8) -> MarkerObservation:
    """Find the marker and lift it; raises CalibrationError when it cannot be used."""
    px = detect_corners(color_bgr, board)
    if px is None:
        raise CalibrationError(
            "marker_not_found",
            f"{name}: no {board.cols}x{board.rows} checkerboard found in the colour image")
    pts = lift_corners(px, depth_mm, cam)
    ok = np.all(np.isfinite(pts), axis=1)
    if ok.mean() < min_lifted_fraction:
        raise CalibrationError(
            "marker_depth_invalid",
            f"{name}: only {int(ok.sum())} of {len(ok)} marker corners have valid depth")
    # the grid centre is the fitted model's origin, so a missing corner does not shift it
    T_cam_board, rms = fit_board(pts, board)
    return MarkerObservation(px, pts, T_cam_board[:3, 3].copy(), rms)
