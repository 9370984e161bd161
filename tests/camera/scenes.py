"""A small local scene for the camera tests: a dome on a table, with Kinect-like faults.

Not the project's generator (edge.synth): just enough structure to test the
cameras -- a table plane, a raised oval "carcass" with a sharp edge, per-frame
depth noise, flying pixels along the edge, and a hole that is never measured.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from edge.bundle import CameraIntrinsics

TABLE_MM = 1150
TOP_MM = 1020


@dataclass
class Scene:
    color_bgr: np.ndarray
    depth_mm: np.ndarray
    camera: CameraIntrinsics
    T_base_camera: np.ndarray
    meta: dict = field(default_factory=dict)
    raw_depth_mm: tuple = ()
    truth: dict | None = None


@lru_cache(maxsize=4)
def truth_depth(w: int, h: int) -> tuple[np.ndarray, np.ndarray]:
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    r2 = ((xx - w / 2) / (0.3 * w)) ** 2 + ((yy - h / 2) / (0.3 * h)) ** 2
    body = r2 < 1.0
    depth = np.where(body, TOP_MM + 60 * r2, TABLE_MM).astype(np.float32)
    return depth, body


def render_frames(seed: int, w: int, h: int, n: int, sigma_mm: float = 4.0, fly_fraction: float = 0.3):
    """n raw frames (n, h, w) uint16 and the noise-free depth."""
    rng = np.random.default_rng(seed)
    depth, body = truth_depth(w, h)
    edge = body ^ np.roll(body, 1, axis=1)
    noise = rng.standard_normal((n, h, w), dtype=np.float32)
    noise *= sigma_mm
    noise += depth
    frames = np.rint(noise).astype(np.uint16)
    ey, ex = np.nonzero(edge)
    for f in frames:  # flying pixels: a mix of carcass top and table along the edge
        hit = rng.random(ey.size) < fly_fraction
        mix = rng.uniform(0.2, 0.8, int(hit.sum()))
        f[ey[hit], ex[hit]] = np.rint(TOP_MM * mix + TABLE_MM * (1 - mix)).astype(np.uint16)
    frames[:, : h // 10, : w // 10] = 0  # a hole: never measured
    return frames, np.rint(depth).astype(np.uint16), body


def scene_fn(seed: int, *, size=(1280, 720), with_depth=True, raw_frames=True, n_frames=10) -> Scene:
    w, h = size
    frames, depth_true, body = render_frames(seed, w, h, n_frames)
    color = np.empty((h, w, 3), np.uint8)
    color[...] = (120, 125, 130)  # steel table
    color[body] = (60, 70, 170 + seed % 40)  # red meat, varies with the seed
    cam = CameraIntrinsics(w, h, 0.47 * w, 0.47 * w, (w - 1) / 2, (h - 1) / 2, (0.01,) + (0.0,) * 7)
    T = np.eye(4)
    T[:3, 3] = (400.0, 300.0, 1200.0)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    truth = {"body": body, "ribs": np.zeros_like(body), "spine": np.zeros_like(body), "depth_true": depth_true}
    return Scene(color, frames[0], cam, T,
                 {"seed": seed, "generator": "tests.camera.scenes"},
                 tuple(frames) if raw_frames else (), truth)


def kinect_scene(index: int, w: int, h: int):
    """For the pyk4a stand-in: one capture's (bgr, registered depth)."""
    frames, _, body = render_frames(1000 + index, w, h, 1)
    color = np.empty((h, w, 3), np.uint8)
    color[...] = (120, 125, 130)
    color[body] = (60, 70, 180)
    return color, frames[0]
