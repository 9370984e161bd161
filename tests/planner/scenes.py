"""Small parametric half-carcass masks for rule and property tests (independent of edge.synth)."""

from __future__ import annotations

import math

import cv2
import numpy as np

W, H = 1280, 720

# Canonical anatomy: hind leg left with a notch in the ventral (bottom) edge, neck right, spine on top.
BODY = [(300, 300), (1000, 280), (1010, 420), (880, 470), (600, 470), (540, 400), (490, 350),
        (440, 400), (320, 420)]
SPINE = [(325, 318), (975, 298), (980, 330), (335, 346)]
RIBS = [(620, 345), (900, 335), (910, 440), (640, 452)]


def _transform(pts, jitter, angle_deg, scale, shift):
    p = np.asarray(pts, dtype=np.float64) + jitter
    c = np.array([650.0, 375.0])
    a = math.radians(angle_deg)
    R = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    return (p - c) @ R.T * scale + c + shift


def masks(seed: int = 0, angle_deg: float = 0.0, scale: float = 1.0, shift=(0.0, 0.0), jitter_px: float = 0.0,
          flip_v: bool = False, flip_h: bool = False) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    out = {}
    for name, poly in (("body", BODY), ("spine", SPINE), ("ribs", RIBS)):
        j = rng.uniform(-jitter_px, jitter_px, size=(len(poly), 2))
        p = _transform(poly, j, angle_deg, scale, np.asarray(shift, float))
        m = np.zeros((H, W), np.uint8)
        cv2.fillPoly(m, [np.round(p * 16).astype(np.int32)], 255, cv2.LINE_8, shift=4)
        if flip_v:
            m = m[::-1]
        if flip_h:
            m = m[:, ::-1]
        out[name] = np.ascontiguousarray(m) > 0
    return out
