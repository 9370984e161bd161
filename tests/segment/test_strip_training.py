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


def _band_strip(w: int = 800, first: int = 100, last: int = 699) -> tuple[np.ndarray, np.ndarray]:
    lab = np.zeros((ss.STRIP_HEIGHT_PX, w), np.uint8)
    lab[30:66, first : last + 1] = 1
    img = np.full((ss.STRIP_HEIGHT_PX, w, 3), 120, np.uint8)
    img[lab == 1] = (200, 210, 220)
    return img, lab


def test_an_end_placed_window_holds_one_of_the_bands_ends_inside_its_margin():
    img, lab = _band_strip()
    rng = np.random.default_rng(3)
    seen = set()
    for _ in range(200):
        _, win = strip._window(rng, img, lab, 256, at_end=True)
        cols = np.nonzero((win == 1).any(axis=0))[0]
        inside = [c for c in (cols[0], cols[-1] + 1) if strip.END_MARGIN_PX <= c <= 256 - strip.END_MARGIN_PX]
        assert inside, f"no end of the band inside the window: spine columns {cols[0]}..{cols[-1]}"
        seen.add(bool(cols[0] > 0))  # the band starts inside (an end on the window's left) or runs in from the edge
    assert seen == {True, False}  # both ends, and both mirror images, turn up
    # anywhere along the strip, most windows of this band hold no end at all
    plain = [strip._window(rng, img, lab, 256)[1] for _ in range(200)]
    assert sum(bool((w == 1).any(axis=0).all()) for w in plain) > 100


def test_with_no_end_share_the_batches_draw_what_the_recipe_always_drew():
    strips = [_band_strip(), _band_strip(600, 50, 500)]
    a, b = np.random.default_rng(11), np.random.default_rng(11)
    xa, ya = strip._batch(a, strips, 4, 256)
    expected = [strip._window(b, *strips[int(b.integers(len(strips)))], 256) for _ in range(4)]
    assert torch.equal(ya, torch.from_numpy(np.stack([lb for _, lb in expected]).astype(np.int64)))
    assert a.random() == b.random()  # the same stream left behind: the shipped recipe's windows unchanged


def test_a_run_can_start_from_the_shipped_strip_weights(tmp_path):
    from pathlib import Path

    shipped = Path(strip.REPO) / "models" / "spine_strip.pt"
    net = strip.initial_net(shipped)
    want = torch.load(shipped, map_location="cpu")["model"]
    assert all(torch.equal(v, want[k]) for k, v in net.state_dict().items())
    fresh = strip.initial_net(None).state_dict()
    assert not all(torch.equal(v, want[k]) for k, v in fresh.items())
    bad = tmp_path / "other.pt"
    torch.save({"widths": (8, 8, 8, 8), "model": {}}, bad)
    with pytest.raises(SystemExit):
        strip.initial_net(bad)


@pytest.mark.parametrize("first, count", [(6_000_000, 2), (1_999_990, 20), (999_999, 2)])
def test_the_segment_trainer_refuses_scenes_outside_the_training_seeds(tmp_path, first, count):
    """As training.strip does: a run on the card's evaluation scenes (6 000 000 ...) or the validation ones
    would score itself (before: training.train took them without a word)."""
    from training import train

    with pytest.raises(SystemExit):
        train.parse(["--out", str(tmp_path / "run"), "--scene-seed", str(first), "--scenes", str(count)])
    train.parse(["--out", str(tmp_path / "run"), "--scene-seed", "1000000", "--scenes", "2"])  # inside: taken
