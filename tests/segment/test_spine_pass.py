"""The spine pass's merge into the segment pass's leads (pure arrays, no network)."""

import numpy as np

from edge.segment import preprocess as pp
from edge.segment import refine, spine_pass
from edge.segment import spine_strip as ss


def _scene():
    """Leads on a 400x200 grid at frame pixels (x, y) = (i, j): carcass everywhere, a spine band
    the segment pass drew too short (x 100..260 of a true 60..340), rows 90..110."""
    h, w = 200, 400
    carcass = np.full((h, w), 3.0, np.float32)
    ribs = np.full((h, w), -2.0, np.float32)
    spine = np.full((h, w), -2.0, np.float32)
    spine[90:111, 100:261] = 6.0
    return [carcass, ribs, spine]


def _strip_and_verdict(leads):
    ys, xs = np.nonzero(refine.lead_labels(leads) == pp.LABEL_SPINE)
    strip = ss.fit_strip(xs, ys, step_px=1.0)
    w, h = strip.size
    mx, my = ss.frame_maps(strip)
    # the strip network's verdict at half resolution: spine over the true band
    truth = ((mx >= 60) & (mx <= 340) & (my >= 90) & (my <= 110)).astype(np.float32)
    half = (truth.reshape(h // 2, 2, w // 2, 2).mean(axis=(1, 3)) - 0.5) * 20.0
    return strip, half.astype(np.float32)


def test_inside_the_strip_its_verdict_decides_the_spine():
    leads = _scene()
    strip, verdict = _strip_and_verdict(leads)
    spine_pass.merge(leads, strip, verdict, 0.0, 0.0, (1.0, 1.0))
    labels = refine.lead_labels(leads)
    spine = labels == pp.LABEL_SPINE
    # the band runs on past the first pass's ends (100, 260) as far as the strip reaches, less its blend
    cols = np.nonzero(spine.any(axis=0))[0]
    reach = max(ss.END_REACH_FRAC * 160, ss.END_REACH_MIN_STEPS)
    assert cols.min() <= 100 - reach + spine_pass.BLEND_STRIP_PX and cols.max() >= 260 + reach - spine_pass.BLEND_STRIP_PX
    rows = np.nonzero(spine.any(axis=1))[0]
    assert rows.min() >= 88 and rows.max() <= 112
    # everything else stays carcass, the other leads untouched
    assert (labels[~spine] == pp.LABEL_CARCASS).all()
    assert np.array_equal(leads[0], _scene()[0]) and np.array_equal(leads[1], _scene()[1])


def test_outside_the_strip_nothing_moves_and_a_no_verdict_keeps_the_first_pass():
    leads = _scene()
    strip, verdict = _strip_and_verdict(leads)
    x0, y0, x1, y1 = ss.frame_bounds(strip)
    spine_pass.merge(leads, strip, verdict, 0.0, 0.0, (1.0, 1.0))
    before = _scene()[2]
    outside = np.ones(before.shape, bool)
    outside[int(np.floor(y0)) : int(np.ceil(y1)) + 1, int(np.floor(x0)) : int(np.ceil(x1)) + 1] = False
    assert np.array_equal(leads[2][outside], before[outside])
    # a strip entirely off the grid changes nothing
    leads = _scene()
    spine_pass.merge(leads, strip, verdict, 5000.0, 5000.0, (1.0, 1.0))
    assert np.array_equal(leads[2], before)


def test_the_verdict_fades_out_towards_the_strip_edges():
    i = np.array([-0.5, 0.0, 3.5, 20.0, 99.5], np.float32)
    weight = spine_pass._edge_weight(i, np.full_like(i, 64.0), (100, 128))
    assert weight[0] == 0.0 and 0.0 < weight[1] < weight[2] < 1.0 and weight[3] == 1.0 and weight[4] == 0.0


# --- the spine pass inside the Segmenter, with the shipped strip network --------------------------

import cv2  # noqa: E402
import pytest  # noqa: E402

from edge.segment import Segmenter, SegmentError  # noqa: E402
from edge.segment.infer import DEFAULT_SPINE_PASS, _shipped_spine  # noqa: E402


@pytest.fixture(scope="module")
def sample(sample_bundles):
    from edge.bundle import read_bundle

    return read_bundle(sample_bundles[0])


def test_the_spine_pass_changes_the_spine_only_inside_its_strip(segmenter, sample):
    with_pass = Segmenter(segmenter.path, min_confidence={}, spine_pass=True)
    without = Segmenter(segmenter.path, min_confidence={}, spine_pass=False)
    a = with_pass.labels(sample.color_bgr, sample.depth_mm, sample.camera)
    b = without.labels(sample.color_bgr, sample.depth_mm, sample.camera)
    changed = a != b
    assert changed.any()  # it does look again
    ys, xs = np.nonzero(b == pp.LABEL_SPINE)
    strip = ss.fit_strip(xs, ys, 1.0)
    x0, y0, x1, y1 = ss.frame_bounds(strip)
    cy, cx = np.nonzero(changed)
    # every change lies in a band around the spine the first pass found (its strip, a few px of slack
    # for the fit's resolution) and is a change to or from spine, but for a pixel or so on the outline
    # (the depth's push is relative to the best class, which the spine's lead can be)
    assert cx.min() >= x0 - 40 and cx.max() <= x1 + 40 and cy.min() >= y0 - 40 and cy.max() <= y1 + 40
    assert np.mean((a[changed] == pp.LABEL_SPINE) | (b[changed] == pp.LABEL_SPINE)) > 0.99
    assert with_pass.spine_sha256 == _shipped_spine()[1] and without.spine_sha256 is None


def test_a_spine_model_with_the_wrong_hash_or_output_is_refused(segmenter, tmp_path):
    path, digest = _shipped_spine()
    with pytest.raises(SegmentError) as exc:
        Segmenter(segmenter.path, spine_pass=(path, "0" * 64))
    assert exc.value.code == "model_hash_mismatch"
    with pytest.raises(SegmentError) as exc:  # the segment network: four classes, not two
        Segmenter(segmenter.path, spine_pass=(segmenter.path, None))
    assert exc.value.code == "model_invalid"
    with pytest.raises(SegmentError) as exc:
        Segmenter(segmenter.path, spine_pass=(tmp_path / "none.onnx", None))
    assert exc.value.code == "model_missing"
    with pytest.raises(ValueError):
        Segmenter(segmenter.path, spine_pass="on")  # the config's word, not the Segmenter's


def test_the_cell_and_the_evaluation_default_to_the_segmenters_spine_pass():
    import argparse
    import inspect

    from edge.config import CellConfig
    from edge.segment import SPINE_PASS_SETTINGS, eval_cmd

    assert SPINE_PASS_SETTINGS[CellConfig().segmenter.spine_pass] == DEFAULT_SPINE_PASS
    assert inspect.signature(Segmenter).parameters["spine_pass"].default == DEFAULT_SPINE_PASS
    assert inspect.signature(eval_cmd.evaluate_bundles).parameters["spine_pass"].default == DEFAULT_SPINE_PASS
    parser = argparse.ArgumentParser()
    eval_cmd.register(parser)
    assert SPINE_PASS_SETTINGS[parser.parse_args([]).spine_pass] == DEFAULT_SPINE_PASS
    assert SPINE_PASS_SETTINGS[parser.parse_args(["--spine-pass", "off"]).spine_pass] is False


def test_auto_looks_again_with_the_shipped_segment_model_only(segmenter):
    from edge.segment.infer import _shipped_spine

    from tests.conftest import REPO

    assert Segmenter(segmenter.path).spine_sha256 == _shipped_spine()[1]
    adapted = REPO / "models" / "site_example" / "model.onnx"  # learnt its plant's spine: no generic second look
    assert Segmenter(adapted).spine_sha256 is None
    assert Segmenter(adapted, spine_pass=True).spine_sha256 == _shipped_spine()[1]


def test_no_spine_found_means_no_strip(segmenter):
    grey = np.full((360, 640, 3), 128, np.uint8)
    seg = Segmenter(segmenter.path, min_confidence={}, spine_pass=True)
    assert (seg.labels(grey) == 0).all()
    cv2.circle(grey, (320, 180), 80, (60, 60, 200), -1)  # a red disc: carcass-like, no band
    labels = seg.labels(grey)
    without = Segmenter(segmenter.path, min_confidence={}, spine_pass=False).labels(grey)
    # the first pass finds carcass and no spine on it, so there is no strip and nothing changes
    assert (without == pp.LABEL_CARCASS).any() and not (without == pp.LABEL_SPINE).any()
    assert np.array_equal(labels, without)
