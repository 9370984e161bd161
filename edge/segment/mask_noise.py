"""The cutting standard's mask noise model (CUTTING.md, Conditioning): masks in, masks out.

``noisy(mask, rng)``: the mask's signed distance to its boundary plus white
noise blurred with a Gaussian of σ = 3 px and scaled to a standard deviation
of 0.7 px, thresholded at 0. The boundary moves by the noise's value there,
so it wanders smoothly by about 0.7 px, the way a good segmenter's boundary
does, and never by a speckle. The uniform perturbations ``dilate``,
``erode`` (by the one-pixel disk, a 3×3 cross) and ``shift`` move every
boundary by one pixel.

``PERTURBATIONS`` names the four as the conditioning figures do; each takes
the three masks {'body', 'ribs', 'spine'} and a numpy Generator and returns
new boolean masks (the noise draws an independent field for each mask).
"""

from __future__ import annotations

from typing import Callable

import cv2
import numpy as np

NOISE_BLUR_SIGMA_PX = 3.0
NOISE_STD_PX = 0.7
ONE_PX_DISK = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))
SHIFTS = ((1, 0), (-1, 0), (0, 1), (0, -1))  # (du, dv): the four one-pixel moves


def signed_distance(mask: np.ndarray) -> np.ndarray:
    """Distance (px) of each pixel centre to the mask's boundary: positive inside, negative outside.

    The boundary lies half-way between an inside and an outside pixel, so
    every pixel is at least 0.5 px from it and a zero field gives the mask back.
    """
    m = np.ascontiguousarray(np.asarray(mask) != 0, dtype=np.uint8)
    if not m.any():
        return np.full(m.shape, -np.inf, np.float32)
    if m.all():
        return np.full(m.shape, np.inf, np.float32)
    inside = cv2.distanceTransform(m, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    outside = cv2.distanceTransform(1 - m, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return np.where(m > 0, inside - 0.5, 0.5 - outside).astype(np.float32)


def smooth_noise(shape: tuple[int, int], rng: np.random.Generator, sigma_px: float = NOISE_BLUR_SIGMA_PX,
                 std_px: float = NOISE_STD_PX) -> np.ndarray:
    """White noise blurred with a Gaussian of ``sigma_px`` and scaled to a standard deviation of ``std_px``."""
    white = rng.standard_normal(shape, dtype=np.float32)
    k = 2 * int(np.ceil(4 * sigma_px)) + 1  # ±4σ: the kernel's tails below 1e-4
    field = cv2.GaussianBlur(white, (k, k), sigma_px, sigmaY=sigma_px, borderType=cv2.BORDER_REFLECT)
    sd = float(field.std())
    return field * np.float32(std_px / sd) if sd > 0 else field


def noisy(mask: np.ndarray, rng: np.random.Generator, sigma_px: float = NOISE_BLUR_SIGMA_PX,
          std_px: float = NOISE_STD_PX) -> np.ndarray:
    """The mask with its boundary moved by smooth noise (the spec's noise model), boolean."""
    m = np.asarray(mask)
    return (signed_distance(m) + smooth_noise(m.shape, rng, sigma_px, std_px)) > 0


def dilate(mask: np.ndarray) -> np.ndarray:
    return cv2.dilate(np.ascontiguousarray(np.asarray(mask) != 0, dtype=np.uint8), ONE_PX_DISK) > 0


def erode(mask: np.ndarray) -> np.ndarray:
    # outside the image counts as outside the mask: a region at the border loses its edge pixel too
    m = np.ascontiguousarray(np.asarray(mask) != 0, dtype=np.uint8)
    return cv2.erode(m, ONE_PX_DISK, borderType=cv2.BORDER_CONSTANT, borderValue=0) > 0


def shift(mask: np.ndarray, du: int, dv: int) -> np.ndarray:
    """The mask moved by (du, dv) whole pixels; what comes in at the border is outside."""
    m = np.asarray(mask) != 0
    out = np.zeros_like(m)
    h, w = m.shape
    src = m[max(0, -dv):h - max(0, dv), max(0, -du):w - max(0, du)]
    out[max(0, dv):max(0, dv) + src.shape[0], max(0, du):max(0, du) + src.shape[1]] = src
    return out


Masks = dict[str, np.ndarray]


def _noise_all(masks: Masks, rng: np.random.Generator) -> Masks:
    return {k: noisy(v, rng) for k, v in masks.items()}


def _shift_all(masks: Masks, rng: np.random.Generator) -> Masks:
    du, dv = SHIFTS[int(rng.integers(len(SHIFTS)))]  # one move for all masks: the whole image slides
    return {k: shift(v, du, dv) for k, v in masks.items()}


PERTURBATIONS: dict[str, Callable[[Masks, np.random.Generator], Masks]] = {
    "noise": _noise_all,
    "dilate": lambda masks, rng: {k: dilate(v) for k, v in masks.items()},
    "erode": lambda masks, rng: {k: erode(v) for k, v in masks.items()},
    "shift": _shift_all,
}
