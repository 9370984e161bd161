"""The spec's mask noise model and the one-pixel perturbations (edge.segment.mask_noise)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from edge.segment import mask_noise as mn

H, W = 360, 640
EDGE_V = 150  # the half-plane's first outside row


def _half_plane() -> np.ndarray:
    m = np.zeros((H, W), bool)
    m[:EDGE_V] = True
    return m


def _blob() -> np.ndarray:
    m = np.zeros((H, W), np.uint8)
    cv2.ellipse(m, (300, 180), (200, 90), 17, 0, 360, 1, -1)
    cv2.circle(m, (480, 120), 60, 1, -1)
    return m.astype(bool)


def _boundary_move(noisy: np.ndarray) -> np.ndarray:
    """Per column, how far the half-plane's edge moved (px); columns near the sides left out."""
    return (noisy.sum(axis=0) - EDGE_V)[20:-20].astype(float)


def test_the_boundary_moves_by_the_stated_standard_deviation():
    moves = np.concatenate([_boundary_move(mn.noisy(_half_plane(), np.random.default_rng(s))) for s in range(8)])
    # A pixel mask moves its edge in whole pixels: round(N(0, 0.7)) has a std of sqrt(0.49 + 1/12) = 0.757.
    assert abs(moves.std() - np.sqrt(mn.NOISE_STD_PX**2 + 1 / 12)) < 0.06, moves.std()
    assert abs(moves.mean()) < 0.1
    field = mn.smooth_noise((H, W), np.random.default_rng(0))
    assert field.std() == pytest.approx(mn.NOISE_STD_PX, rel=1e-4)


def test_the_noise_is_smooth():
    rng = np.random.default_rng(3)
    out = mn.noisy(_half_plane(), rng)
    # every column stays one run from the top: the edge wanders, it never speckles
    assert all(np.all(np.diff(out[:, u].astype(np.int8)) <= 0) for u in range(W))
    moves = _boundary_move(out)
    assert np.abs(np.diff(moves)).max() <= 1
    near, far = (np.corrcoef(moves[:-k], moves[k:])[0, 1] for k in (1, 30))
    assert near > 0.8 and abs(far) < 0.3, (near, far)  # correlated over a few σ = 3 px, not beyond
    n, _ = cv2.connectedComponents(mn.noisy(_blob(), rng).astype(np.uint8), connectivity=8)
    assert n == 2  # the background and one region


def test_the_noise_is_deterministic_per_seed():
    m = _blob()
    a, b = mn.noisy(m, np.random.default_rng(11)), mn.noisy(m, np.random.default_rng(11))
    c = mn.noisy(m, np.random.default_rng(12))
    assert a.dtype == bool and np.array_equal(a, b)
    assert not np.array_equal(a, c)
    assert 0 < np.count_nonzero(a ^ m) < 0.1 * m.sum()


def test_zero_noise_gives_the_mask_back():
    m = _blob()
    assert np.array_equal(mn.noisy(m, np.random.default_rng(0), std_px=0.0), m)
    assert not mn.noisy(np.zeros((H, W), bool), np.random.default_rng(0)).any()


def test_dilate_and_erode_move_every_boundary_by_one_pixel():
    m = _blob()
    sd = mn.signed_distance(m)
    # the pixels one pixel (4-neighbour) outside the boundary, and one inside it
    assert np.array_equal(mn.dilate(m) & ~m, np.isclose(sd, -0.5))
    assert np.array_equal(m & ~mn.erode(m), np.isclose(sd, 0.5))


def test_erode_treats_the_image_border_as_outside():
    m = np.zeros((20, 30), bool)
    m[:, :10] = True
    assert not mn.erode(m)[:, 0].any() and mn.erode(m)[1:-1, 1:9].all()


@pytest.mark.parametrize("du,dv", mn.SHIFTS)
def test_shift_moves_the_mask_by_one_pixel(du, dv):
    m = _blob()
    s = mn.shift(m, du, dv)
    assert s.sum() == m.sum()  # the blob is clear of the border
    assert np.array_equal(np.roll(m, (dv, du), axis=(0, 1)), s)


def test_shift_drops_what_leaves_the_image():
    m = np.ones((4, 5), bool)
    assert mn.shift(m, 1, 0)[:, 0].sum() == 0 and mn.shift(m, 1, 0).sum() == 16
    assert mn.shift(m, 0, -1)[-1].sum() == 0


def test_the_perturbations_take_and_give_the_three_masks():
    masks = {"body": _blob(), "ribs": _blob(), "spine": _blob()}
    for name, perturb in mn.PERTURBATIONS.items():
        a = perturb(masks, np.random.default_rng(5))
        b = perturb(masks, np.random.default_rng(5))
        assert set(a) == set(masks), name
        assert all(a[k].dtype == bool and np.array_equal(a[k], b[k]) for k in masks), name
        assert all(not np.array_equal(a[k], masks[k]) for k in masks), name
    noisy = mn.PERTURBATIONS["noise"](masks, np.random.default_rng(5))
    assert not np.array_equal(noisy["body"], noisy["ribs"])  # an independent field for each mask
