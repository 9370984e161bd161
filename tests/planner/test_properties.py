"""Properties of the planner over randomly posed carcasses (hypothesis)."""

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


@SETTINGS
@given(poses)
def test_the_four_flips_give_the_same_points_mapped_back(pose):
    ref = _plan(scenes.masks(**pose))
    for fv, fh in ((True, False), (False, True), (True, True)):
        p = _plan(scenes.masks(**pose, flip_v=fv, flip_h=fh))
        assert p.orientation.flip_vertical != ref.orientation.flip_vertical or not fv
        for k in ref.keypoints:
            assert np.allclose(_unflip(p.keypoints[k], fv, fh), ref.keypoints[k], atol=1e-9), k
        for k in ref.curves:
            assert np.allclose(_unflip(p.curves[k], fv, fh), ref.curves[k], atol=1e-9), k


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
    to_spine = cv2.distanceTransform((~m["spine"]).astype(np.uint8), cv2.DIST_L2, 5)

    def near_edge(pt, extra=None):
        u, v = int(round(pt[0])), int(round(pt[1]))
        d = to_out[v, u] if m["body"][v, u] else 0.0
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
