"""The spine strip's geometry: fitted to a band, one-to-one, its inverse exact."""

import cv2
import numpy as np
import pytest

from edge.segment import spine_strip as ss


def _band(angle_deg: float, bow_px: float, length_px: int = 600, thick_px: int = 30):
    """A bowed band's pixels in a 1280x720 frame, and the mask."""
    mask = np.zeros((720, 1280), np.uint8)
    s = np.linspace(-length_px / 2, length_px / 2, 200)
    centre = np.column_stack([s, bow_px * (2 * s / length_px) ** 2])
    a = np.deg2rad(angle_deg)
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    pts = centre @ rot.T + (640, 360)
    cv2.polylines(mask, [np.round(pts).astype(np.int32)], False, 1, thick_px)
    ys, xs = np.nonzero(mask)
    return xs, ys, mask


@pytest.mark.parametrize("angle", [-25.0, 0.0, 10.0, 170.0])
def test_the_strip_straightens_a_bowed_band_and_maps_back_exactly(angle):
    xs, ys, mask = _band(angle, bow_px=25.0)
    strip = ss.fit_strip(xs, ys, step_px=1.0)
    assert strip is not None and strip.along[0] >= 0  # one orientation whatever the band's
    w, h = strip.size
    assert h == ss.STRIP_HEIGHT_PX and w % ss.STRIP_MULTIPLE_PX == 0
    mx, my = ss.frame_maps(strip)
    straight = cv2.remap(mask.astype(np.float32), mx, my, cv2.INTER_LINEAR) > 0.5
    rows = np.nonzero(straight.any(axis=1))[0]
    # straightened: the band lies across the strip's middle rows, about as thick as drawn
    assert abs((rows.min() + rows.max()) / 2 - h / 2) < 4 and 26 <= rows.max() - rows.min() + 1 <= 36
    # the band's ends lie inside the strip, with room beyond them
    cols = np.nonzero(straight.any(axis=0))[0]
    assert cols.min() >= ss.END_REACH_MIN_STEPS - 2 and cols.max() <= w - ss.END_REACH_MIN_STEPS + 1
    i, j = ss.strip_coords(strip, mx, my)  # the inverse, at every strip pixel's centre
    grid_i, grid_j = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    assert np.abs(i - grid_i).max() < 1e-3 and np.abs(j - grid_j).max() < 1e-3


def test_too_few_pixels_give_no_strip():
    assert ss.fit_strip(np.arange(5), np.arange(5), 1.0) is None
    xs, ys, _ = _band(0.0, 0.0)
    assert ss.fit_strip(xs, ys, 0.0) is None


def test_a_stray_pixel_does_not_stretch_the_strip():
    xs, ys, _ = _band(0.0, 0.0)
    clean = ss.fit_strip(xs, ys, 1.0)
    stray = ss.fit_strip(np.append(xs, 1270), np.append(ys, 360), 1.0)
    assert abs(clean.size[0] - stray.size[0]) <= ss.STRIP_MULTIPLE_PX


def test_the_frame_bounds_hold_every_strip_pixel():
    xs, ys, _ = _band(20.0, 30.0)
    strip = ss.fit_strip(xs, ys, step_px=1.3)
    mx, my = ss.frame_maps(strip)
    x0, y0, x1, y1 = ss.frame_bounds(strip)
    assert x0 <= mx.min() and mx.max() <= x1 and y0 <= my.min() and my.max() <= y1
    assert mx.min() - x0 < 2 * strip.step_px and x1 - mx.max() < 2 * strip.step_px


def test_the_grid_form_of_the_inverse_agrees_with_the_pointwise_one():
    xs, ys, _ = _band(-15.0, 20.0)
    strip = ss.fit_strip(xs, ys, step_px=1.1)
    gx, gy = np.arange(300, 980, 1.7), np.arange(150, 560, 2.3)
    i, j = ss.strip_coords(strip, gx[None, :], gy[:, None])
    mx, my = np.meshgrid(gx, gy)
    i0, j0 = ss.strip_coords(strip, mx, my)
    assert i.shape == (len(gy), len(gx)) and i.dtype == np.float32
    assert np.abs(i - i0).max() < 2e-3 and np.abs(j - j0).max() < 2e-3
