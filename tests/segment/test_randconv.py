"""The random-convolution augmentation (training.augment.random_convolution) and its shares: needs torch."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="the train extra (torch) is not installed")

from training import augment, strip, train  # noqa: E402


def _step_image() -> np.ndarray:
    img = np.zeros((64, 96, 3), np.uint8)
    img[:, :, :] = (40, 60, 200)
    img[:, 48:, :] = (220, 200, 180)  # a vertical edge at x = 48
    rng = np.random.default_rng(0)
    return np.clip(img + rng.normal(0, 3, img.shape), 0, 255).astype(np.uint8)


def test_it_recolours_but_keeps_the_edges_where_they_are():
    img = _step_image()
    rng = np.random.default_rng(5)
    changed = 0
    for _ in range(40):
        out = augment.random_convolution(rng, img)
        assert out.shape == img.shape and out.dtype == np.uint8
        changed += int(np.abs(out.astype(int) - img).mean() > 5)
        grad = np.abs(np.diff(out.astype(np.float32), axis=1)).sum(axis=(0, 2))
        if grad.max() > 10 * np.median(grad) + 1:  # an edge is left: it has not moved by more than 2 px
            assert abs(int(np.argmax(grad)) - 47) <= 2
    assert changed > 20  # most draws really change the colours


def test_the_same_draw_gives_the_same_image():
    img = _step_image()
    a = augment.random_convolution(np.random.default_rng(9), img)
    b = augment.random_convolution(np.random.default_rng(9), img)
    assert np.array_equal(a, b)


def test_a_share_of_none_leaves_the_strip_batches_as_they_were():
    lab = np.zeros((96, 300), np.uint8)
    lab[30:60, 40:260] = 1
    img = np.full((96, 300, 3), 120, np.uint8)
    strips = [(img, lab)]
    a, b = np.random.default_rng(2), np.random.default_rng(2)
    xa, _ = strip._batch(a, strips, 3, 256, 0.0, 0.0)
    xb, _ = strip._batch(b, strips, 3, 256)
    assert torch.equal(xa, xb) and a.random() == b.random()
    xc, _ = strip._batch(np.random.default_rng(2), strips, 3, 256, 0.0, 1.0)
    assert not torch.equal(xa, xc)


@pytest.mark.parametrize("argv", [["--randconv-share", "1.5"], ["--randconv-share", "-0.1"]])
def test_a_share_outside_0_to_1_is_refused(argv, tmp_path):
    with pytest.raises(SystemExit):
        train.parse(["--out", str(tmp_path)] + argv)
    with pytest.raises(SystemExit):
        strip.main(["--out", str(tmp_path)] + argv)
