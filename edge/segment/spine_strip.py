"""The spine band's strip: the band straightened into a fixed-height image (numpy + OpenCV only).

The spine is a long, thin band (20-40 px thick at 1280x720 in a crop about
1 000 px wide), so the segment pass sees it through a few logit cells. The
strip follows the band's centre line, fitted to a spine mask, at 1.5 times the
segment pass's resolution and straightened, so a small network can look at it
closely (edge.segment.spine_pass). Frame point p and strip pixel (i, j):

    s = (p - origin) . along          (along the band, frame px)
    t = (p - origin) . across - bend(s)   (across it, from the centre line)
    i = (s - s0) / step_px - 0.5,  j = t / step_px + height / 2 - 0.5

with bend a quadratic in s: the band may bow a little, never fold, so the
mapping is one-to-one and its inverse exact.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

STRIP_HEIGHT_PX = 96  # strip pixels across the band: a thick end (60 px) and the centre line's error fit
STRIP_MULTIPLE_PX = 16  # the strip network downsamples by 16
# Strip pixels per segment-pass input pixel. 2.0 (and 128 px across, the same frame
# coverage) scored the same on own scenes and cost 2 ms more at 1280x720 (models/README.md).
STRIP_SCALE = 1.5
# Beyond the mask's ends the strip runs on by this share of the band's length (and
# at least this many frame px of 1280x720-scale), where a first pass ends the band early.
END_REACH_FRAC = 0.15
END_REACH_MIN_STEPS = 24
MIN_SPINE_PIXELS = 20


@dataclass(frozen=True)
class Strip:
    """Where the strip lies in the frame (all in frame pixels) and its size in strip pixels."""

    origin: tuple[float, float]
    along: tuple[float, float]  # unit vector along the band, pointing to +x
    across: tuple[float, float]  # unit normal, ``along`` turned by +90 degrees (image axes)
    bend: tuple[float, float, float]  # the centre line's offset across, c0 + c1 s + c2 s^2
    s0: float  # where the strip starts along the band
    step_px: float  # frame px per strip px
    size: tuple[int, int]  # (width, height)


def fit_strip(xs: np.ndarray, ys: np.ndarray, step_px: float, *, reach_frac: float = END_REACH_FRAC) -> Strip | None:
    """The strip around spine pixels at frame coordinates (xs, ys); None when there are too few.

    The band's direction is the points' principal axis, its centre line a
    least-squares quadratic across that axis, its ends the 0.5th and 99.5th
    percentiles along it (a stray pixel does not stretch it), run on by
    ``reach_frac`` of its length.
    """
    xs, ys = np.asarray(xs, np.float64).ravel(), np.asarray(ys, np.float64).ravel()
    if xs.size < MIN_SPINE_PIXELS or step_px <= 0:
        return None
    cx, cy = float(xs.mean()), float(ys.mean())
    dx, dy = xs - cx, ys - cy
    cov = np.array([[dx @ dx, dx @ dy], [dx @ dy, dy @ dy]])
    w, v = np.linalg.eigh(cov)
    ax, ay = v[:, int(np.argmax(w))]
    if ax < 0 or (ax == 0 and ay < 0):
        ax, ay = -ax, -ay
    nx, ny = -ay, ax
    s = dx * ax + dy * ay
    t = dx * nx + dy * ny
    lo, hi = np.percentile(s, [0.5, 99.5])
    if hi - lo < 4 * step_px:
        return None
    c2, c1, c0 = np.polyfit(s, t, 2)
    reach = max(reach_frac * (hi - lo), END_REACH_MIN_STEPS * step_px)
    s0, s1 = lo - reach, hi + reach
    width = int(-(-((s1 - s0) / step_px) // STRIP_MULTIPLE_PX) * STRIP_MULTIPLE_PX)
    return Strip((cx, cy), (float(ax), float(ay)), (float(nx), float(ny)), (float(c0), float(c1), float(c2)),
                 float(s0), float(step_px), (width, STRIP_HEIGHT_PX))


def _bend(strip: Strip, s: np.ndarray) -> np.ndarray:
    c0, c1, c2 = strip.bend
    return c0 + s * (c1 + s * c2)


def _to_frame(strip: Strip, s: np.ndarray, off: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Frame x and y of the points at ``s`` along the axis and ``off`` across it (broadcast)."""
    (ox, oy), (ax, ay), (nx, ny) = strip.origin, strip.along, strip.across
    return ox + s * ax + off * nx, oy + s * ay + off * ny


def frame_maps(strip: Strip) -> tuple[np.ndarray, np.ndarray]:
    """float32 (height, width) maps of every strip pixel's frame x and y (for cv2.remap from the frame)."""
    w, h = strip.size
    s = strip.s0 + (np.arange(w, dtype=np.float64) + 0.5) * strip.step_px
    t = (np.arange(h, dtype=np.float64) + 0.5 - h / 2) * strip.step_px
    map_x, map_y = _to_frame(strip, s[None, :], t[:, None] + _bend(strip, s)[None, :])
    return map_x.astype(np.float32), map_y.astype(np.float32)


def strip_coords(strip: Strip, xs: np.ndarray, ys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Strip pixel coordinates (i, j), float32, of frame points (the inverse of frame_maps); ``xs`` and
    ``ys`` broadcast, so a row of columns and a column of rows give a whole grid."""
    (ox, oy), (ax, ay), (nx, ny) = strip.origin, strip.along, strip.across
    dx, dy = np.asarray(xs, np.float64) - ox, np.asarray(ys, np.float64) - oy
    s = dx * ax + dy * ay
    t = dx * nx + dy * ny - _bend(strip, s)
    i = (s - strip.s0) / strip.step_px - 0.5
    j = t / strip.step_px + strip.size[1] / 2 - 0.5
    return i.astype(np.float32), j.astype(np.float32)


def frame_bounds(strip: Strip) -> tuple[float, float, float, float]:
    """(x0, y0, x1, y1): the frame rectangle the strip covers (to its pixels' outer edges).

    Across the band the mapping is linear, so its extremes lie on the first and
    last rows; those rows are mapped at their outer edges, every column."""
    w, h = strip.size
    s = strip.s0 + np.arange(w + 1, dtype=np.float64) * strip.step_px
    t = np.array([-h / 2, h / 2])[:, None] * strip.step_px
    xs, ys = _to_frame(strip, s[None, :], t + _bend(strip, s)[None, :])
    return float(xs.min()), float(ys.min()), float(xs.max()), float(ys.max())
