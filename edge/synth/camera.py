"""The synthetic Kinect: colour intrinsics per unit, pose above the table, rays.

A cell has one camera, so intrinsics come from a small pool of virtual units
(deterministic per colour mode and unit number) rather than from the scene
seed: the per-pixel rays (an undistortion of every pixel, the slow part) are
then computed once per unit and cached.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from edge.bundle import CameraIntrinsics
from edge.geometry import pixel_rays, rigid_transform, rotation_xyz

N_UNITS = 6  # virtual camera units per colour mode
FX_PER_WIDTH = 0.47  # Azure Kinect colour, 16:9 and 4:3 modes alike (90° horizontal)


@lru_cache(maxsize=64)
def camera_unit(width: int, height: int, unit: int) -> CameraIntrinsics:
    """Intrinsics of virtual unit ``unit`` in a colour mode; small rational distortion."""
    rng = np.random.default_rng([0x4B494E, width, height, unit])
    fx = FX_PER_WIDTH * width * rng.uniform(0.97, 1.03)
    fy = fx * rng.uniform(1.0, 1.0016)
    cx = (width - 1) / 2 + rng.normal(0, 0.002 * width)
    cy = (height - 1) / 2 + rng.normal(0, 0.004 * height)
    dist = (
        rng.uniform(0.07, 0.10), rng.uniform(-0.06, -0.04), rng.normal(0, 4e-4), rng.normal(0, 4e-4),
        rng.uniform(0.008, 0.017), rng.uniform(0.0, 0.022), rng.uniform(-0.014, 0.002), rng.uniform(0.0, 0.004),
    )
    return CameraIntrinsics(width, height, round(fx, 4), round(fy, 4), round(cx, 4), round(cy, 4),
                            tuple(round(float(d), 6) for d in dist))


@lru_cache(maxsize=N_UNITS)
def _rays_cached(cam: CameraIntrinsics) -> tuple[np.ndarray, np.ndarray]:
    xy = pixel_rays(cam)
    x = np.ascontiguousarray(xy[..., 0], dtype=np.float32)
    y = np.ascontiguousarray(xy[..., 1], dtype=np.float32)
    x.setflags(write=False)
    y.setflags(write=False)
    return x, y


def rays(cam: CameraIntrinsics) -> tuple[np.ndarray, np.ndarray]:
    """Normalised ray (x/z, y/z) of every pixel, float32 (H, W) each; cached per camera."""
    return _rays_cached(cam)


def camera_pose(height_mm: float, xy_mm: tuple[float, float], tilt_deg: tuple[float, float],
                yaw_deg: float) -> np.ndarray:
    """T_base_camera for a camera looking down at the table (base z up, table at z = 0).

    Untilted, camera x runs along base x and camera y along base -y (as the
    mounting in the samples); tilt is about the camera's own x and y axes.
    """
    down = np.diag([1.0, -1.0, -1.0])
    R = rotation_xyz(0.0, 0.0, np.deg2rad(yaw_deg)) @ down @ rotation_xyz(
        np.deg2rad(tilt_deg[0]), np.deg2rad(tilt_deg[1]), 0.0)
    return rigid_transform(R, np.array([xy_mm[0], xy_mm[1], height_mm]))
