"""Properties of the v2 planner over randomly posed carcasses (hypothesis)."""

from __future__ import annotations

import cv2
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from edge.planner import plan_masks

from . import scenes

poses = st.fixed_dictionaries({
    "seed": st.integers(0, 10_000),
    "angle_deg": st.floats(-15, 15),
    "scale": st.floats(0.8, 1.15),
    "shift": st.tuples(st.floats(-60, 60), st.floats(-40, 40)),
    "jitter_px": st.floats(0, 6),
})
SETTINGS = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _plan(m):
    return plan_masks(m["body"], m["ribs"], m["spine"])


def _unflip(pts, fv, fh):
    p = np.array(pts, dtype=float).reshape(-1, 2)
    if fh:
        p[:, 0] = scenes.W - 1 - p[:, 0]
    if fv:
        p[:, 1] = scenes.H - 1 - p[:, 1]
    return p


def _broken(m: dict[str, np.ndarray], gap_at: float | None) -> dict[str, np.ndarray]:
    """The spine cut across by a 5 px gap at a share of its length (None: whole)."""
    if gap_at is None:
        return m
    cols = np.flatnonzero(m["spine"].any(axis=0))
    u = int(cols[0] + gap_at * (cols[-1] - cols[0]))
    spine = m["spine"].copy()
    spine[:, u:u + 5] = False
    return dict(m, spine=spine)


def _flipped(m: dict[str, np.ndarray], fv: bool, fh: bool) -> dict[str, np.ndarray]:
    return {k: np.ascontiguousarray(v[::-1 if fv else 1, ::-1 if fh else 1]) for k, v in m.items()}


@SETTINGS
@given(poses, st.one_of(st.none(), st.floats(0.05, 0.95)))
def test_the_four_flips_give_the_same_points_mapped_back(pose, gap_at):
    m = _broken(scenes.masks(**pose), gap_at)
    ref = _plan(m)
    for fv, fh in ((True, False), (False, True), (True, True)):
        p = _plan(_flipped(m, fv, fh))
        assert p.orientation.flip_vertical != ref.orientation.flip_vertical or not fv
        for k in ref.keypoints:
            assert np.allclose(_unflip(p.keypoints[k], fv, fh), ref.keypoints[k], atol=1e-9), k
        for k in ref.curves:
            assert np.allclose(_unflip(p.curves[k], fv, fh), ref.curves[k], atol=1e-9), k


@SETTINGS
@given(poses, st.integers(-40, 40), st.integers(-30, 30))
def test_a_whole_pixel_shift_shifts_the_plan_by_the_same(pose, du, dv):
    m = scenes.masks(**pose)
    ref = _plan(m)
    moved = _plan({k: np.roll(np.roll(v, dv, axis=0), du, axis=1) for k, v in m.items()})
    for k in ref.keypoints:
        assert np.allclose(np.subtract(moved.keypoints[k], ref.keypoints[k]), (du, dv), atol=1e-9), k
    for k in ref.curves:
        assert np.allclose(moved.curves[k] - ref.curves[k], (du, dv), atol=1e-9), k


def _smooth_noise(mask: np.ndarray, rng: np.random.Generator, sd_px: float = 0.7) -> np.ndarray:
    """The spec's noise model: signed distance plus white noise blurred (σ = 3 px) to sd_px, at 0."""
    m = mask.astype(np.uint8)
    signed = cv2.distanceTransform(m, cv2.DIST_L2, 5) - cv2.distanceTransform(1 - m, cv2.DIST_L2, 5)
    noise = cv2.GaussianBlur(rng.standard_normal(mask.shape).astype(np.float32), (0, 0), 3.0)
    return signed + noise * (sd_px / noise.std()) > 0


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(poses, st.integers(0, 2**32 - 1))
def test_small_boundary_noise_moves_key_points_little(pose, seed):
    # v1 moved P6 by hundreds of pixels under such noise; v2's points stay within a few.
    m = scenes.masks(**pose)
    ref = _plan(m)
    rng = np.random.default_rng(seed)
    noisy = _plan({k: _smooth_noise(v, rng) for k, v in m.items()})
    for k in ref.keypoints:
        assert np.hypot(*np.subtract(noisy.keypoints[k], ref.keypoints[k])) <= 6.0, k


def _boundary(mask: np.ndarray) -> np.ndarray:
    m = mask.astype(np.uint8)
    return (m - cv2.erode(m, np.ones((3, 3), np.uint8))) > 0  # pixels with an 8-neighbour outside


def _on(mask: np.ndarray, p) -> bool:
    return bool(mask[int(round(p[1])), int(round(p[0]))])


def _dist_to_outside(mask: np.ndarray) -> np.ndarray:
    return cv2.distanceTransform(mask.astype(np.uint8), cv2.DIST_L2, 5)


@SETTINGS
@given(poses, st.booleans(), st.booleans())
def test_p1_to_p6_lie_on_their_regions_contour(pose, fv, fh):
    m = scenes.masks(**pose, flip_v=fv, flip_h=fh)
    p = _plan(m)
    rib_edge, spine_edge = _boundary(m["ribs"]), _boundary(m["spine"])
    for k in ("P1", "P2", "P3"):
        assert _on(rib_edge, p.keypoints[k]), k
    for k in ("P4", "P5", "P6"):
        assert _on(spine_edge, p.keypoints[k]), k
    assert _on(_boundary(m["body"]), p.keypoints["P7"])


@SETTINGS
@given(poses, st.booleans(), st.booleans())
def test_every_curve_ends_on_the_body_outline_and_g3_g5_stop_before_the_spine(pose, fv, fh):
    m = scenes.masks(**pose, flip_v=fv, flip_h=fh)
    p = _plan(m)
    to_out = _dist_to_outside(m["body"])
    to_body = cv2.distanceTransform((~m["body"]).astype(np.uint8), cv2.DIST_L2, 5)
    to_spine = cv2.distanceTransform((~m["spine"]).astype(np.uint8), cv2.DIST_L2, 5)

    def near_edge(pt, extra=None):
        """Within 1.5 px of the outline from either side (a ray that overshoots the body lands outside it,
        far from it: before, every point outside the body counted as on the outline)."""
        u, v = int(round(pt[0])), int(round(pt[1]))
        d = to_out[v, u] if m["body"][v, u] else to_body[v, u]
        if extra is not None:
            d = min(d, extra[v, u])
        return d <= 1.5

    c = p.curves
    for name, end in (("G1", c["G1"][-1]), ("G2", c["G2"][-1]), ("G3", c["G3"][-1]), ("G4", c["G4"][-1])):
        assert near_edge(end), name
    # E_S ends: at the body outline or just before the spine.
    assert near_edge(c["G3"][0], to_spine) and near_edge(c["G5"][0], to_spine)
    # The ray parts of G3 and G5 (up to P1 / P2) never enter the spine.
    for name, k in (("G3", "P1"), ("G5", "P2")):
        pts = c[name]
        stop = int(np.flatnonzero(np.all(np.isclose(pts, p.keypoints[k]), axis=1))[0])
        # A sample's pixel is round-half-up in the canonical view: half-down on a flipped axis.
        iu = (np.ceil(pts[:stop + 1, 0] - 0.5) if fh else np.floor(pts[:stop + 1, 0] + 0.5)).astype(int)
        iv = (np.ceil(pts[:stop + 1, 1] - 0.5) if fv else np.floor(pts[:stop + 1, 1] + 0.5)).astype(int)
        assert not m["spine"][iv, iu].any(), name
