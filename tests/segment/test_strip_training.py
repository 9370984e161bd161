"""The spine pass's training recipe (training/strip.py) end to end on a tiny budget: needs torch."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="the train extra (torch) is not installed")

from edge.bundle import read_bundle  # noqa: E402
from edge.segment import Segmenter  # noqa: E402
from edge.segment import spine_strip as ss  # noqa: E402
from training import strip  # noqa: E402


def test_strips_are_cut_around_the_truth_spine_with_its_label():
    from edge.synth import generate_scene

    b = generate_scene(1_109_000, with_depth=False)
    pairs = strip.cut_strips(b.color_bgr, b.truth["spine"], b.truth["body"], np.random.default_rng(0))
    assert len(pairs) == strip.STRIPS_PER_SCENE
    for img, lab in pairs:
        assert img.shape == (ss.STRIP_HEIGHT_PX, lab.shape[1], 3) and lab.dtype == np.uint8
        assert 0.05 < lab.mean() < 0.6  # the band is in it, with room around it
        rows = np.nonzero(lab.any(axis=1))[0]
        assert abs((rows.min() + rows.max()) / 2 - ss.STRIP_HEIGHT_PX / 2) < 20  # straightened, about centred


def test_the_recipe_trains_exports_and_the_segmenter_runs_it(tmp_path, segmenter, sample_bundles):
    out = tmp_path / "run"
    rc = strip.main(["--out", str(out), "--cache-root", str(tmp_path / "cache"), "--scenes", "2", "--val-scenes", "1",
                     "--steps", "2", "--batch", "2", "--workers", "1", "--export", str(tmp_path / "strip.onnx")])
    assert rc == 0 and (out / "final.pt").exists()
    seg = Segmenter(segmenter.path, min_confidence={}, spine_pass=(tmp_path / "strip.onnx", None))
    b = read_bundle(sample_bundles[0])
    labels = seg.labels(b.color_bgr, b.depth_mm, b.camera)
    assert labels.shape == b.color_bgr.shape[:2]
    with pytest.raises(SystemExit):  # the scenes must be training seeds
        strip.main(["--out", str(out), "--scene-seed", "6000000"])
