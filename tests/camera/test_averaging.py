"""Depth averaging: noise falls as 1/sqrt(N), flying pixels do not bias edges,
holes stay holes, too few valid samples means no value; the fast version
equals the plain definition."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from edge.camera import averaging
from edge.camera.averaging import average_depth, average_depth_reference, sorting_network

FG_MM, BG_MM = 1000, 1400


def curved_surface(h: int = 160, w: int = 200) -> np.ndarray:
    yy, xx = np.mgrid[0:h, 0:w]
    return 1050.0 + 40.0 * np.sin(xx / 30.0) * np.cos(yy / 25.0)


def test_error_falls_as_one_over_sqrt_n():
    rng = np.random.default_rng(7)
    truth = curved_surface()
    sigma = 8.0
    ns = (1, 2, 4, 8, 16)
    rms = []
    for n in ns:
        frames = np.rint(truth + rng.normal(0, sigma, (n, *truth.shape))).astype(np.uint16)
        avg = average_depth(frames, min_valid=min(5, n))
        assert np.count_nonzero(avg) / avg.size > 0.99
        err = avg[avg > 0].astype(float) - truth[avg > 0]
        rms.append(float(np.sqrt(np.mean(err ** 2))))
    for n, r in zip(ns, rms):
        # rounding to whole mm adds 1/12 mm^2; rejection beyond ~3 sigma trims a little
        expected = np.sqrt(sigma ** 2 / n + 1 / 12)
        assert 0.8 * expected < r < 1.15 * expected, (n, r, expected)
    slope = np.polyfit(np.log(ns), np.log(rms), 1)[0]
    assert -0.58 < slope < -0.42, slope


def step_edge_frames(rng, n=10, h=120, w=160, fly_fraction=0.3):
    """Foreground left of column w//2, background right; the two columns at the
    edge see mixed returns (flying pixels) in fly_fraction of the frames."""
    truth = np.full((h, w), BG_MM, np.float64)
    truth[:, : w // 2] = FG_MM
    frames = np.rint(truth + rng.normal(0, 3.0, (n, h, w))).astype(np.uint16)
    edge_cols = [w // 2 - 1, w // 2]
    fly = np.zeros((n, h, w), bool)
    fly[:, :, edge_cols] = rng.random((n, h, 2)) < fly_fraction
    mix = rng.uniform(0.15, 0.85, (n, h, w))
    frames[fly] = np.rint(FG_MM * mix + BG_MM * (1 - mix))[fly].astype(np.uint16)
    return frames, truth, edge_cols


def test_flying_pixels_do_not_bias_edges():
    rng = np.random.default_rng(11)
    frames, truth, edge_cols = step_edge_frames(rng)
    avg = average_depth(frames)
    at_edge = avg[:, edge_cols].astype(float)
    valid = at_edge > 0
    # a pixel whose returns mostly fly has no value rather than a wrong one
    assert valid.mean() > 0.8
    err = np.abs(at_edge - truth[:, edge_cols])[valid]
    assert np.mean(err) < 2.0 and np.quantile(err, 0.99) < 6.0
    # no phantom surface between the foreground and the background
    assert not np.any((at_edge > FG_MM + 30) & (at_edge < BG_MM - 30))
    # the test can fail: a plain mean of the valid samples is pulled far off
    plain = frames.astype(float).mean(axis=0)[:, edge_cols]
    assert np.mean(np.abs(plain - truth[:, edge_cols])) > 30


def test_holes_stay_holes():
    rng = np.random.default_rng(3)
    truth = curved_surface(100, 120)
    frames = np.rint(truth + rng.normal(0, 3.0, (10, *truth.shape))).astype(np.uint16)
    frames[:, 20:40, 30:60] = 0  # never measured (multipath, out of range)
    frames[:6, 60:80, 30:60] = 0  # measured in 4 of 10 frames: fewer than min_valid = 5
    frames[:5, 60:80, 70:100] = 0  # measured in 5 of 10 frames: enough
    avg = average_depth(frames, min_valid=5)
    assert not avg[20:40, 30:60].any()
    assert not avg[60:80, 30:60].any()
    assert avg[60:80, 70:100].all()
    assert np.abs(avg[60:80, 70:100] - truth[60:80, 70:100]).max() < 8
    # holes are not filled from their neighbours, and do not spread
    assert avg[19, 30:60].all() and avg[40, 30:60].all() and avg[20:40, 29].all()


def test_fewer_than_min_valid_kept_is_invalid():
    px = lambda *v: np.array(v, np.uint16).reshape(-1, 1, 1)  # noqa: E731
    # 4 valid samples, min_valid 5 -> invalid; min_valid 4 -> their mean
    assert average_depth(px(1000, 1002, 1004, 1006, 0, 0, 0, 0, 0, 0), min_valid=5)[0, 0] == 0
    assert average_depth(px(1000, 1002, 1004, 1006, 0, 0, 0, 0, 0, 0), min_valid=4)[0, 0] == 1003
    # 10 valid samples that disagree: the median 1250 has no sample within 25 mm
    assert average_depth(px(1000, 1000, 1000, 1000, 1200, 1300, 1400, 1500, 1600, 1700))[0, 0] == 0
    # outliers are rejected, not averaged in: 7 agree, 3 fly
    assert average_depth(px(1000, 1001, 999, 1000, 1002, 998, 1000, 1180, 1250, 700))[0, 0] == 1000
    # with 6 of 10 agreeing but only 5 required, the 6 decide
    assert average_depth(px(2000, 2010, 2004, 2006, 2002, 2008, 0, 0, 1500, 2600))[0, 0] == 2005
    # fewer frames than min_valid: all of them must be kept
    assert average_depth(px(1000, 1004, 1008))[0, 0] == 1004
    assert average_depth(px(1000, 1004, 0))[0, 0] == 0


def random_stack(rng, n, h, w):
    base = rng.integers(1, 4000, (1, h, w))
    f = np.rint(base + rng.normal(0, rng.uniform(0, 30), (n, h, w))).astype(np.int64)
    f[rng.random((n, h, w)) < rng.uniform(0, 0.6)] = 0
    fly = rng.random((n, h, w)) < 0.15
    f[fly] += rng.integers(-300, 300, int(fly.sum()))
    extreme = rng.random((n, h, w)) < 0.02  # the ends of the uint16 range
    f[extreme] = rng.choice([1, 2, 65534, 65535], int(extreme.sum()))
    return np.clip(f, 0, 65535).astype(np.uint16)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2 ** 32 - 1), n=st.integers(1, 16), min_valid=st.integers(1, 9),
       outlier_mm=st.sampled_from([0.0, 0.4, 1.0, 5.0, 12.5, 25.0, 25.5, 100.0, 40000.0]))
def test_fast_version_equals_the_definition(seed, n, min_valid, outlier_mm):
    rng = np.random.default_rng(seed)
    h, w = int(rng.integers(1, 30)), int(rng.integers(1, 30))
    frames = random_stack(rng, n, h, w)
    got = average_depth(frames, min_valid, outlier_mm)
    want = average_depth_reference(frames, min_valid, outlier_mm)
    assert got.dtype == np.uint16 and got.shape == (h, w)
    np.testing.assert_array_equal(got, want)


def test_threads_and_tiles_give_the_same_result(monkeypatch):
    monkeypatch.setattr(averaging, "TILE_PX", 4096)
    rng = np.random.default_rng(5)
    frames = random_stack(rng, 10, 97, 211)  # several tiles, a ragged last one
    one = average_depth(frames, workers=1)
    two = average_depth(frames, workers=2)
    np.testing.assert_array_equal(one, two)
    np.testing.assert_array_equal(one, average_depth_reference(frames))


def test_input_is_not_modified_and_other_integer_types_are_accepted():
    rng = np.random.default_rng(9)
    frames = random_stack(rng, 10, 20, 30)
    before = frames.copy()
    out = average_depth(frames)
    np.testing.assert_array_equal(frames, before)
    np.testing.assert_array_equal(average_depth(frames.astype(np.int32)), out)


@pytest.mark.parametrize("bad, kwargs", [
    (np.zeros((4, 4), np.uint16), {}),
    (np.zeros((0, 4, 4), np.uint16), {}),
    (np.zeros((3, 4, 4), np.float32), {}),
    (np.full((3, 4, 4), -1, np.int32), {}),
    (np.full((3, 4, 4), 70000, np.int32), {}),
    (np.zeros((256, 2, 2), np.uint16), {}),
    (np.zeros((3, 4, 4), np.uint16), {"min_valid": 0}),
    (np.zeros((3, 4, 4), np.uint16), {"outlier_mm": -1.0}),
    (np.zeros((3, 4, 4), np.uint16), {"outlier_mm": float("nan")}),
])
def test_bad_input_is_refused(bad, kwargs):
    with pytest.raises(ValueError):
        average_depth(bad, **kwargs)


@pytest.mark.parametrize("n", range(1, 13))
def test_sorting_network_sorts_every_zero_one_input(n):
    # the 0-1 principle: a comparator network that sorts all 2^n 0/1 inputs sorts everything
    net = sorting_network(n)
    x = np.array(list(itertools.product([0, 1], repeat=n)), np.uint8).T.copy()
    for i, j in net:
        lo, hi = np.minimum(x[i], x[j]), np.maximum(x[i], x[j])
        x[i], x[j] = lo, hi
    assert np.all(np.diff(x.astype(int), axis=0) >= 0)
    assert all(i < j < n for i, j in net)
