"""Camera geometry: the colour camera's rational model, pixels <-> 3D, frames.

Pure functions on arrays. Units: pixels, millimetres. Camera frame: x right,
y down, z along the optical axis (depth.png's distance is this z).
"""

from __future__ import annotations

import cv2
import numpy as np

from edge.bundle import CameraIntrinsics

# The default undistortPoints stops after 5 iterations and was seen 3.85 px
# off at the corners of a Kinect-like rational model; 40 iterations to 1e-10
# converge everywhere inside the image.
_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-10)


def undistort_pixels(px: np.ndarray, cam: CameraIntrinsics) -> np.ndarray:
    """Pixels (N, 2) -> normalised image coordinates (N, 2): x/z, y/z."""
    pts = np.ascontiguousarray(np.asarray(px, dtype=np.float64).reshape(-1, 1, 2))
    if pts.shape[0] == 0:
        return np.zeros((0, 2))
    out = cv2.undistortPoints(pts, cam.matrix, cam.dist_coeffs, None, None, None, _UNDISTORT_CRITERIA)
    return out.reshape(-1, 2)


def backproject(px: np.ndarray, z_mm: np.ndarray, cam: CameraIntrinsics) -> np.ndarray:
    """Pixels (N, 2) with depth along the optical axis (N,) -> camera points (N, 3)."""
    xy = undistort_pixels(px, cam)
    z = np.asarray(z_mm, dtype=np.float64).reshape(-1)
    return np.column_stack([xy[:, 0] * z, xy[:, 1] * z, z])


def project(points_cam: np.ndarray, cam: CameraIntrinsics) -> np.ndarray:
    """Camera points (N, 3) -> distorted pixels (N, 2)."""
    pts = np.ascontiguousarray(np.asarray(points_cam, dtype=np.float64).reshape(-1, 1, 3))
    if pts.shape[0] == 0:
        return np.zeros((0, 2))
    px, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), cam.matrix, cam.dist_coeffs)
    return px.reshape(-1, 2)


def transform(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a 4x4 rigid transform to points (N, 3)."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    return p @ T[:3, :3].T + T[:3, 3]


def invert_rigid(T: np.ndarray) -> np.ndarray:
    R, t = T[:3, :3], T[:3, 3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ t
    return out


def pixel_rays(cam: CameraIntrinsics) -> np.ndarray:
    """Normalised (x/z, y/z) for every pixel centre, shape (H, W, 2). For renderers."""
    u, v = np.meshgrid(np.arange(cam.width, dtype=np.float64), np.arange(cam.height, dtype=np.float64))
    xy = undistort_pixels(np.column_stack([u.ravel(), v.ravel()]), cam)
    return xy.reshape(cam.height, cam.width, 2)


def rigid_transform(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def rotation_xyz(rx: float, ry: float, rz: float) -> np.ndarray:
    """Rotation matrix from angles in radians, applied x then y then z."""
    cx, sx, cy, sy, cz, sz = np.cos(rx), np.sin(rx), np.cos(ry), np.sin(ry), np.cos(rz), np.sin(rz)
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx
