"""Frame sanity: is this colour image and depth map worth planning from?

Pure functions that return a problem ``(code, message)`` or None; the camera
turns a problem into a CameraError. Statistics are taken on a regular
subsample (every 4th pixel each way) so that a 4K frame costs ~1 ms.

Thresholds, and why:
- black: 99% of the pixels darker than 16/255 -- lens cap, lights off, a dead
  colour stream (the SDK gives zeros). A dark carcass on a steel table under
  the cell's lights is far above this.
- saturated: more than half of the pixels at 250+ in all channels -- the
  exposure is blown (lamp in view, auto-exposure lost) and the segmenter
  would see a white sheet.
- depth: fewer than ``MIN_DEPTH_FRACTION`` valid pixels after averaging --
  the depth stream is dead or the scene is out of range; real captures of the
  table at 1.0-1.2 m are mostly valid.
"""

from __future__ import annotations

import numpy as np

BLACK_LEVEL = 16
BLACK_QUANTILE = 0.99
SATURATED_LEVEL = 250
SATURATED_FRACTION = 0.5
MIN_DEPTH_FRACTION = 0.01
STEP = 4

Problem = tuple[str, str]


def _shape_problem(img: np.ndarray, dtype: type, shape: tuple[int, ...], what: str) -> Problem | None:
    if not isinstance(img, np.ndarray):
        return "frame_malformed", f"{what}: no image (got {type(img).__name__})"
    if img.dtype != dtype or img.shape != shape:
        return "frame_malformed", (f"{what}: expected {np.dtype(dtype).name} {shape}, "
                                   f"got {img.dtype} {img.shape}")
    return None


def color_problem(color_bgr: np.ndarray, size: tuple[int, int]) -> Problem | None:
    w, h = size
    bad = _shape_problem(color_bgr, np.uint8, (h, w, 3), "colour image")
    if bad:
        return bad
    sub = color_bgr[::STEP, ::STEP]
    brightest = sub.max(axis=2)
    q = float(np.quantile(brightest, BLACK_QUANTILE))
    if q < BLACK_LEVEL:
        return "color_black", (f"colour image is black: {BLACK_QUANTILE:.0%} of pixels below "
                               f"{BLACK_LEVEL}/255 (lens covered, lights off or no colour stream)")
    blown = float((sub.min(axis=2) >= SATURATED_LEVEL).mean())
    if blown > SATURATED_FRACTION:
        return "color_saturated", (f"colour image is saturated: {blown:.0%} of pixels at "
                                   f"{SATURATED_LEVEL}+ in every channel (exposure blown)")
    return None


def raw_depth_problem(raw_depth: np.ndarray, size: tuple[int, int]) -> Problem | None:
    w, h = size
    if not isinstance(raw_depth, np.ndarray) or raw_depth.ndim != 3:
        return "frame_malformed", f"raw depth: expected (N, {h}, {w}) uint16 frames"
    bad = _shape_problem(raw_depth[0], np.uint16, (h, w), "depth frame")
    if bad:
        return bad
    if not raw_depth[:, ::STEP, ::STEP].any():
        return "depth_all_invalid", f"all {raw_depth.shape[0]} depth frames are invalid (no measurement anywhere)"
    return None


def depth_valid_fraction(depth_mm: np.ndarray) -> float:
    return float(np.count_nonzero(depth_mm[::STEP, ::STEP])) / max(1, depth_mm[::STEP, ::STEP].size)


def depth_problem(depth_mm: np.ndarray, min_fraction: float = MIN_DEPTH_FRACTION) -> Problem | None:
    frac = depth_valid_fraction(depth_mm)
    if frac < min_fraction or frac == 0.0:
        return "depth_all_invalid", (f"only {frac:.2%} of the averaged depth is valid "
                                     f"(needs {min_fraction:.2%}): depth stream dead or scene out of range")
    return None
