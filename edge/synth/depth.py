"""Kinect-like depth noise on the true depth, frame by frame (ToF, registered to colour).

What a real Azure Kinect does to a carcass on a steel table, and what is
modelled here, each from ``SceneParams``:

- random error per frame, growing with distance (sigma ~ z^2) and on dark,
  weakly reflecting surfaces; a little spatially correlated error and a
  per-frame offset wobble;
- flying pixels: at depth edges a frame sometimes returns a mix of the near
  and the far surface;
- multipath: concave parts (pits of the surface, the table right beside a
  tall side of the carcass or a fixture) read a few mm too far and drop out
  more often; holes there persist over frames;
- saturation on specular highlights and low signal on very dark things:
  invalid (0);
- registration shadow: the depth camera sits ``BASELINE_MM`` beside the
  colour camera (towards -x of the colour camera), so table just beside a
  near object's +u edge is not seen by it: 0 after the depth-to-colour
  transformation;
- the NFOV depth mode does not cover the corners of a 16:9 colour image
  (``depth_fov_limited``);
- a systematic bias (``depth_bias_mm``, 0 unless set): calibration error.
"""

from __future__ import annotations

import cv2
import numpy as np

from edge.bundle import CameraIntrinsics
from edge.synth.appearance import TABLE, fbm, noise_tile
from edge.synth.camera import rays
from edge.synth.params import SceneParams

BASELINE_MM = 32.0
EDGE_JUMP_MM = 8.0  # neighbour depth step that makes an edge
NFOV_HALF_TAN = (0.767, 0.637)  # tan(75°/2), tan(65°/2)


def noisy_frames(rng: np.random.Generator, p: SceneParams, depth_true: np.ndarray, cls: np.ndarray,
                 height_mm: np.ndarray, color: np.ndarray, n_frames: int, cam: CameraIntrinsics) -> np.ndarray:
    """(n_frames, H, W) uint16 raw frames from true depth (float mm, along the optical axis)."""
    h, w = depth_true.shape
    z = depth_true.astype(np.float32)
    lum = color.mean(axis=2, dtype=np.float32) / 255.0
    sigma = np.float32(p.depth_sigma_1m_mm) * (z / 1000.0) ** 2 * (1.0 + 0.8 * (1.0 - lum))

    # edges and the near/far surfaces around them (for flying pixels)
    k3 = np.ones((3, 3), np.uint8)
    near = cv2.erode(z, k3)
    far = cv2.dilate(z, k3)
    edge = (far - near) > EDGE_JUMP_MM
    ei = np.flatnonzero(edge)

    # concavity: pits of the surface (black top-hat in depth) and table corners beside tall things
    ksz = max(15, int(0.025 * w) | 1)
    kern = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (ksz, ksz))
    tophat = z - cv2.morphologyEx(z, cv2.MORPH_OPEN, kern)
    tall = (height_mm > 15.0).astype(np.uint8)
    corner_w = max(3, int(0.006 * w))
    corner = (cv2.dilate(tall, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * corner_w + 1,) * 2)) > 0) & (cls == TABLE)
    concave = np.clip((tophat - 4.0) / 10.0, 0, 1)
    bias = np.float32(p.depth_bias_mm) + np.float32(p.multipath_mm) * np.maximum(concave, 0.6 * corner)

    # dropouts: persistent holes in risky places, flicker elsewhere
    sat = (color.min(axis=2) > 250) | (lum < 0.03)
    risk = np.float32(p.hole_rate) * (0.6 * concave + 0.5 * corner + 0.7 * sat)
    blobs = fbm(rng, (h // 4 + 1, w // 4 + 1), 6, octaves=2)
    blobs = cv2.resize(blobs, (w, h), interpolation=cv2.INTER_LINEAR) > 1.2
    persistent = blobs & (risk > 0.2)
    never = _registration_shadow(z, cam.fx) | (depth_true <= 0)
    if p.depth_fov_limited:
        rx, ry = rays(cam)
        ax, ay = np.abs(rx) / NFOV_HALF_TAN[0], np.abs(ry) / NFOV_HALF_TAN[1]
        never |= (ax > 1) | (ay > 1) | (ax + ay > 1.55)
    ri = np.flatnonzero(risk > 0.01)
    rr = risk.ravel()[ri]

    lowf = cv2.resize(fbm(rng, (h // 16 + 1, w // 16 + 1), 4, octaves=2), (w, h), interpolation=cv2.INTER_LINEAR)
    base = z + bias
    frames = np.empty((n_frames, h, w), np.uint16)
    for f in range(n_frames):
        fr = base + sigma * (noise_tile(rng, h, w) + 0.25 * np.float32(rng.normal()) * lowf)
        fr += np.float32(rng.normal(0, 0.08))
        flat = fr.ravel()
        if ei.size:
            fly = ei[rng.random(ei.size) < p.flying_pixel_prob * 0.5]
            lam = rng.random(fly.size).astype(np.float32)
            flat[fly] = near.ravel()[fly] * lam + far.ravel()[fly] * (1 - lam)
        bad = np.zeros(h * w, bool)
        bad[ri[rng.random(ri.size) < rr * 0.3]] = True
        bad[rng.integers(0, h * w, int(rng.poisson(h * w * 2e-4)))] = True
        bad = bad.reshape(h, w) | never | (persistent & (rng.random() < 0.9))
        out = np.clip(np.rint(fr), 0, 65535).astype(np.uint16)
        out[bad] = 0
        frames[f] = out
    return frames


def _registration_shadow(z: np.ndarray, fx: float) -> np.ndarray:
    """Pixels the depth camera (BASELINE_MM towards -u) cannot see: just +u of a near edge."""
    h, w = z.shape
    kmax = max(2, int(np.ceil(fx * BASELINE_MM * (1 / 900.0 - 1 / 1250.0))) + 1)
    out = np.zeros((h, w), bool)
    valid = z > 0
    zs = np.where(valid, z, np.inf)
    for j in range(1, kmax + 1):
        left = zs[:, :-j]
        here = zs[:, j:]
        gap = fx * BASELINE_MM * (1.0 / left - 1.0 / here)  # px the near point hides to its +u
        out[:, j:] |= (left < here - EDGE_JUMP_MM) & (gap > j)
    return out
