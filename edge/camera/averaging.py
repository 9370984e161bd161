"""Averaging of N raw depth frames into one: per-pixel mean of valid samples.

Pure function. Flying pixels (mixed foreground/background returns at edges)
are rejected as outliers from the per-pixel median before the mean, so they
do not bias edges; a pixel with too few valid samples stays invalid (0).
"""

from __future__ import annotations

import numpy as np


def average_depth(frames: np.ndarray, min_valid: int = 5, outlier_mm: float = 25.0) -> np.ndarray:
    """frames (N, H, W) uint16 (0 = invalid) -> (H, W) uint16."""
    stack = np.asarray(frames)
    if stack.ndim != 3 or stack.shape[0] == 0:
        raise ValueError(f"frames must be (N, H, W) with N >= 1, got {stack.shape}")
    data = stack.astype(np.float32)
    valid = stack > 0
    data[~valid] = np.nan
    with np.errstate(all="ignore"):
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            med = np.nanmedian(data, axis=0)
            keep = valid & (np.abs(data - med) <= outlier_mm)
            count = keep.sum(axis=0)
            total = np.where(keep, data, 0.0).sum(axis=0)
            mean = total / np.maximum(count, 1)
    out = np.where(count >= min(min_valid, stack.shape[0]), np.rint(mean), 0)
    return out.astype(np.uint16)
