"""Flip averaging of the segment pass (Segmenter(flips=...))."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from edge.segment import Segmenter
from edge.segment import preprocess as pp


@pytest.fixture(scope="module")
def image(sample_bundles):
    return cv2.imread(str(sample_bundles[0] / "color.png"))


def test_four_flips_make_the_labels_mirror_with_the_image(segmenter, image):
    """Averaged over the four mirror images of the ribs' and spine's window, the network's answer
    depends far less on which way the carcass lies: mirroring the photo mirrors the labels, above
    all where the bones are (outside the window only the first pass speaks)."""
    # the spine pass (not mirrored) apart: this is about the segment pass's flips
    seg4 = Segmenter(segmenter.path, flips=4, min_confidence={}, spine_pass=False)
    plain = Segmenter(segmenter.path, flips=1, min_confidence={}, spine_pass=False)
    for axis in (0, 1):
        mirrored = np.ascontiguousarray(np.flip(image, axis))
        a, b = seg4.labels(image), np.flip(seg4.labels(mirrored), axis)
        a1, b1 = plain.labels(image), np.flip(plain.labels(mirrored), axis)
        bones = (a >= 2) | (b >= 2) | (a1 >= 2) | (b1 >= 2)
        assert np.mean((a != b)[bones]) < 0.6 * np.mean((a1 != b1)[bones])
        assert np.mean(a != b) < 0.75 * np.mean(a1 != b1)


def test_the_mirrored_passes_cover_the_bones_window_only():
    """The window: the ribs' and spine's box widened by the margin, sides whole multiples of the
    network's 16 px (8 logit cells), inside the grid; the weights fall to 0 at inner edges only."""
    labels = np.zeros((144, 256), np.uint8)
    labels[40:60, 100:150] = pp.LABEL_RIBS
    labels[30:35, 90:170] = pp.LABEL_SPINE
    y0, y1, x0, x1 = pp.flip_window(labels)
    assert y0 <= 30 - pp.FLIP_MARGIN_CELLS and y1 >= 60 + pp.FLIP_MARGIN_CELLS
    assert x0 <= 90 - pp.FLIP_MARGIN_CELLS and x1 >= 170 + pp.FLIP_MARGIN_CELLS
    assert (y1 - y0) % 8 == 0 and (x1 - x0) % 8 == 0 and (y1 - y0) < 144 and (x1 - x0) < 256
    w = pp.window_weights((y0, y1, x0, x1), labels.shape)
    assert w.shape == (y1 - y0, x1 - x0) and w.max() == 1.0 and 0 < w[0, 0] < 0.2
    near_edge = np.zeros((144, 256), np.uint8)
    near_edge[0:10, 0:20] = pp.LABEL_SPINE  # at the grid's corner: no ramp on the grid's own border
    win = pp.flip_window(near_edge)
    assert win[0] == 0 and win[2] == 0 and pp.window_weights(win, labels.shape)[0, 0] == 1.0
    assert pp.flip_window(np.ones((144, 256), np.uint8)) is None  # carcass only: no window, no extra pass


def test_two_flips_differ_from_none_and_keep_the_size(segmenter, image):
    one, two = (Segmenter(segmenter.path, flips=k, min_confidence={}).labels(image) for k in (1, 2))
    assert one.shape == two.shape == image.shape[:2]
    assert 0 < np.mean(one != two) < 0.02


def test_bad_flips_are_refused(segmenter):
    with pytest.raises(ValueError):
        Segmenter(segmenter.path, flips=3)


def test_the_cell_and_the_evaluation_default_to_the_segmenters_flips():
    import inspect

    from edge.config import CellConfig
    from edge.segment import eval_cmd
    from edge.segment.infer import DEFAULT_FLIPS

    assert CellConfig().segmenter.flips == DEFAULT_FLIPS
    assert inspect.signature(Segmenter).parameters["flips"].default == DEFAULT_FLIPS
    assert inspect.signature(eval_cmd.evaluate_bundles).parameters["flips"].default == DEFAULT_FLIPS


@pytest.mark.parametrize("box", [(100.0, 200.0, 900.0, 200.0), (300.0, 50.0, 200.0, 600.0), (40.0, 40.0, 300.0, 300.0)])
def test_the_crop_is_16_by_9_and_holds_the_carcass_with_its_margin(box):
    """Wide, tall and square carcass boxes: the crop grows to 16:9, never shrinks (a shrink cut off the shank
    and the neck on 5 of 40 scenes, where the samples, all near 16:9, could not show it)."""
    x, y, w, h = box
    c = pp.crop_box(x, y, w, h)
    assert abs(c.w / c.h - pp.SEGMENT_SIZE[0] / pp.SEGMENT_SIZE[1]) < 0.01
    mx = max(pp.CROP_MIN_MARGIN_PX, pp.CROP_MARGIN_FRAC * w)
    my = max(pp.CROP_MIN_MARGIN_PX, pp.CROP_MARGIN_FRAC * h)
    assert c.x0 <= x - mx + 1 and c.y0 <= y - my + 1 and c.x0 + c.w >= x + w + mx - 1 and c.y0 + c.h >= y + h + my - 1


def test_a_window_on_the_grids_far_borders_keeps_its_weight_there():
    """An edge of the window on the grid's own border has no context beyond it to lack: weight 1 there, at
    the far borders as at the near ones (before, only the top-left was tested)."""
    w = pp.window_weights((112, 144, 48, 256), (144, 256))
    assert w[-1, -1] == 1.0 and w[-1, 100] == 1.0 and w[20, -1] == 1.0
    assert w[0, 100] < 1.0 and w[20, 0] < 1.0  # the edges inside the grid still ramp
