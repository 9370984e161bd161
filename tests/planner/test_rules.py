"""CUTTING.md rule by rule, on masks whose answer is known by construction."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from edge.errors import PlanError
from edge.planner import plan_masks
from edge.planner.curves import chain_avoiding, chain_lower, densify, ray_to_edge
from edge.planner.extremes import aligned_extremes, hind_leg_notch, normal_of_ribs, rectangle_tilt
from edge.planner.regions import clean_and_check, fill_holes, largest_component, orientation_flips

from . import scenes


def rect_mask(cx, cy, w, h, angle_deg, shape=(400, 400)):
    m = np.zeros(shape, np.uint8)
    box = cv2.boxPoints(((cx, cy), (w, h), angle_deg))
    cv2.fillPoly(m, [np.round(box).astype(np.int32)], 1)
    return m


# ---------------------------------------------------------------- inputs


def test_largest_component_keeps_biggest_8_connected():
    m = np.zeros((50, 50), np.uint8)
    m[5:10, 5:10] = 1  # 25
    m[20:30, 20:30] = 1  # 100
    m[30, 30] = 1  # touches the big one diagonally: 8-connected, joins it
    out = largest_component(m)
    assert out.sum() == 101 and out[5, 5] == 0 and out[30, 30] == 1


def test_largest_component_tie_goes_to_first_in_raster_order():
    m = np.zeros((40, 40), np.uint8)
    m[30:34, 2:6] = 1  # lower, left
    m[2:6, 30:34] = 1  # upper, right: first in raster order
    out = largest_component(m)
    assert out[3, 31] == 1 and out[31, 3] == 0


def test_fill_holes_fills_inner_pockets_not_outer_bays():
    m = np.zeros((40, 40), np.uint8)
    m[5:35, 5:35] = 1
    m[15:20, 15:20] = 0  # hole
    m[0:20, 25:28] = 0  # bay open to the outside through row 5
    out = fill_holes(m)
    assert out[17, 17] == 1 and out[10, 26] == 0


def test_hole_connected_only_diagonally_is_still_a_hole():
    # Background is 4-connected when foreground is 8-connected: a diagonal gap does not let it out.
    m = np.ones((9, 9), np.uint8)
    m[0, :] = m[-1, :] = m[:, 0] = m[:, -1] = 0
    m[4, 4] = 0
    m[1, 1] = 0
    m[2, 2] = 0  # diagonal chain from the outer background toward the centre
    out = fill_holes(m)
    assert out[4, 4] == 1 and out[2, 2] == 1


@pytest.mark.parametrize("mutate,code", [
    (lambda m: m.update(ribs=np.zeros_like(m["ribs"])), "region_missing"),
    (lambda m: m.update(body=np.zeros_like(m["body"])), "region_missing"),
    (lambda m: m.update(spine=np.zeros_like(m["spine"])), "region_missing"),
])
def test_missing_region_is_implausible(mutate, code):
    m = scenes.masks()
    mutate(m)
    with pytest.raises(PlanError) as e:
        plan_masks(m["body"], m["ribs"], m["spine"])
    assert e.value.code == code


def test_region_under_two_percent_of_body_is_implausible():
    m = scenes.masks()
    body_area = m["body"].sum()
    ribs = np.zeros_like(m["ribs"])
    side = int(math.sqrt(0.019 * body_area))
    ribs[360:360 + side, 700:700 + side] = True
    with pytest.raises(PlanError) as e:
        plan_masks(m["body"], ribs, m["spine"])
    assert e.value.code == "region_too_small"
    side = int(math.sqrt(0.021 * body_area)) + 1
    ribs[360:360 + side, 700:700 + side] = True
    plan_masks(m["body"], ribs, m["spine"])  # just above: plausible


def test_region_more_than_ten_percent_outside_body_is_implausible():
    m = scenes.masks()
    spine = m["spine"].copy()
    area = spine.sum()
    # Grow the spine upward out of the body by ~15 % of its area.
    rows = np.flatnonzero(spine.any(axis=1))
    cols = np.flatnonzero(spine.any(axis=0))
    extra = int(0.15 * area / len(cols)) + 1
    spine[rows[0] - extra - 20:rows[0] - 20 + 1, cols[0]:cols[-1] + 1] = True
    spine[rows[0] - 20:rows[0] + 1, cols[0]:cols[-1] + 1] = True  # keep it one component
    with pytest.raises(PlanError) as e:
        plan_masks(m["body"], m["ribs"], spine)
    assert e.value.code == "region_outside_body"


def test_mask_shapes_must_agree():
    m = scenes.masks()
    with pytest.raises(PlanError) as e:
        plan_masks(m["body"], m["ribs"][:-1], m["spine"])
    assert e.value.code == "mask_shape_mismatch"


# ---------------------------------------------------------------- orientation


@pytest.mark.parametrize("fv,fh", [(False, False), (True, False), (False, True), (True, True)])
def test_flips_are_read_from_centroids(fv, fh):
    m = scenes.masks(flip_v=fv, flip_h=fh)
    r = clean_and_check(*(m[k].view(np.uint8) for k in ("body", "ribs", "spine")))
    assert orientation_flips(r) == (fv, fh)
    assert plan_masks(m["body"], m["ribs"], m["spine"]).orientation.to_json() == {"flip_vertical": fv, "flip_horizontal": fh}


# ---------------------------------------------------------------- aligned extremes


@pytest.mark.parametrize("angle", [-44.0, -30.0, -10.0, 0.0, 7.5, 20.0, 44.0])
def test_rectangle_tilt_is_the_flattest_edge(angle):
    m = rect_mask(200, 200, 220, 90, angle)
    contour = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)[0][0].reshape(-1, 2).astype(float)
    alpha, long_side = rectangle_tilt(contour)
    assert abs(math.degrees(alpha) - angle) < 1.0
    assert -45.0 < math.degrees(alpha) <= 45.0
    assert abs(long_side - 220) < 3


def test_rectangle_tilt_of_a_square_at_45_degrees_is_positive():
    # Both edge directions are ±45°: the tie goes to the positive one.
    m = rect_mask(200, 200, 120, 120, 45.0)
    contour = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)[0][0].reshape(-1, 2).astype(float)
    alpha, _ = rectangle_tilt(contour)
    assert math.degrees(alpha) > 0


def test_aligned_extremes_of_a_tilted_rectangle_are_its_side_midpoints():
    angle = 15.0
    m = rect_mask(200, 200, 240, 80, angle)
    ex = aligned_extremes(m)
    a = math.radians(angle)
    along, across = np.array([math.cos(a), math.sin(a)]), np.array([-math.sin(a), math.cos(a)])
    c = np.array([200.0, 200.0])
    # Each lies on its side of the rectangle (the staircase of pixels decides where along it).
    for (p, _), axis, half, span in ((ex.min_u, along, -120, 40), (ex.max_u, along, 120, 40), (ex.max_v, across, 40, 120)):
        d = p - c
        assert abs(d @ axis - half) < 1.5
        other = across if axis is along else along
        assert abs(d @ other) <= span + 1
    for p, i in (ex.min_u, ex.max_u, ex.max_v):
        assert np.array_equal(ex.contour[i], p)  # a contour point, not a rotated copy


def test_tied_extremes_choose_the_contour_point_nearest_the_tied_mean():
    # An axis-aligned rectangle: the whole left side ties for min u'; its middle is chosen.
    m = np.zeros((100, 200), np.uint8)
    m[20:61, 30:171] = 1
    ex = aligned_extremes(m)
    assert tuple(ex.min_u[0]) == (30.0, 40.0)
    assert tuple(ex.max_u[0]) == (170.0, 40.0)
    assert tuple(ex.max_v[0]) == (100.0, 60.0)


def test_rib_normal_points_down_along_the_near_vertical_side():
    for deg in (-40, -10, 0, 10, 40):
        n = normal_of_ribs(math.radians(deg))
        assert n[1] > 0 and abs(np.linalg.norm(n) - 1) < 1e-12
        assert abs(n @ [math.cos(math.radians(deg)), math.sin(math.radians(deg))]) < 1e-12


# ---------------------------------------------------------------- P7


def test_notch_is_lowest_pixel_of_narrowest_column_in_window():
    body = np.zeros((300, 1000), np.uint8)
    body[100:200, 100:900] = 1  # L = 799, window u in [300, 499]
    body[150:200, 380:391] = 0  # a notch 11 columns wide from below: width 50 there
    p7 = hind_leg_notch(body)
    assert 380 <= p7[0] <= 390 and p7[1] == 149


def test_notch_tie_goes_to_smallest_u_and_median_ignores_a_one_column_spike():
    body = np.zeros((300, 1000), np.uint8)
    body[100:200, 100:900] = 1
    body[120:200, 320] = 0  # a single narrow column: the running median (k = 9) smooths it away
    p7 = hind_leg_notch(body)
    # Every smoothed width is 100: the tie goes to the window's first column.
    assert p7[0] == math.ceil(100 + 799 / 4) and p7[1] == 199


def test_notch_window_uses_neighbour_widths_outside_it():
    body = np.zeros((300, 1000), np.uint8)
    body[100:200, 100:900] = 1
    lo = math.ceil(100 + 799 / 4)
    body[160:200, lo - 4:lo + 1] = 0  # narrow band ending at the window's first column
    p7 = hind_leg_notch(body)
    # With neighbours outside the window counted, the first column's median is the narrow width.
    assert p7[0] == lo and p7[1] == 159


# ---------------------------------------------------------------- rays and chains


def test_ray_stops_at_last_sample_inside_body():
    body = np.zeros((100, 100), np.uint8)
    body[:, :60] = 1  # inside for u <= 59; a sample's pixel rounds half up, so u < 59.5
    end = ray_to_edge(body, np.array([10.0, 50.0]), np.array([1.0, 0.0]))
    assert end[1] == 50.0 and end[0] == 59.0  # 11, 11.5, ... 59.0 inside, 59.5 -> pixel 60 outside


def test_ray_stops_before_spine_and_returns_start_when_first_sample_is_out():
    body = np.ones((100, 100), np.uint8)
    spine = np.zeros_like(body)
    spine[:20, :] = 1
    end = ray_to_edge(body, np.array([50.0, 60.0]), np.array([0.0, -1.0]), stop01=spine)
    assert end[1] == 19.5  # 19.5 rounds half up to row 20 (not spine); 19.0 is spine
    start = np.array([50.0, 20.0])  # first sample 19.0 is already spine
    assert np.array_equal(ray_to_edge(body, start, np.array([0.0, -1.0]), stop01=spine), start)


def test_ray_without_direction_is_refused():
    with pytest.raises(PlanError) as e:
        ray_to_edge(np.ones((10, 10), np.uint8), np.array([5.0, 5.0]), np.array([0.0, 0.0]))
    assert e.value.code == "degenerate_geometry"


def _square_contour():
    m = np.zeros((50, 50), np.uint8)
    m[10:41, 10:41] = 1
    return cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)[0][0].reshape(-1, 2).astype(float)


def test_chain_avoids_the_third_point():
    c = _square_contour()
    idx = {tuple(p): i for i, p in enumerate(c)}
    ia, ib = idx[(10.0, 10.0)], idx[(40.0, 40.0)]
    via_top_right = chain_avoiding(c, ia, ib, np.array([10.0, 40.0]))  # avoid bottom-left
    assert not np.any(np.all(via_top_right == [10.0, 40.0], axis=1))
    assert np.any(np.all(via_top_right == [40.0, 10.0], axis=1))
    assert tuple(via_top_right[0]) == (10.0, 10.0) and tuple(via_top_right[-1]) == (40.0, 40.0)


def test_chain_takes_shorter_path_when_the_avoided_point_is_an_end():
    c = _square_contour()
    idx = {tuple(p): i for i, p in enumerate(c)}
    ia, ib = idx[(10.0, 10.0)], idx[(25.0, 10.0)]
    path = chain_avoiding(c, ia, ib, np.array([25.0, 10.0]))
    assert len(path) == 16


def test_lower_chain_has_larger_mean_v():
    c = _square_contour()
    idx = {tuple(p): i for i, p in enumerate(c)}
    path = chain_lower(c, idx[(10.0, 25.0)], idx[(40.0, 25.0)])
    assert path[:, 1].mean() > 25 and np.any(np.all(path == [25.0, 40.0], axis=1))


def test_densify_keeps_vertices_and_spacing():
    poly = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 3.5]])
    d = densify(poly)
    assert np.all(np.linalg.norm(np.diff(d, axis=0), axis=1) <= 1.0 + 1e-12)
    for v in poly:
        assert np.any(np.all(np.isclose(d, v), axis=1))


# ---------------------------------------------------------------- curves


def test_curves_follow_the_table():
    m = scenes.masks()
    p = plan_masks(m["body"], m["ribs"], m["spine"])
    k, c = p.keypoints, p.curves
    assert np.allclose(c["G1"][0], k["P7"]) and np.any(np.all(np.isclose(c["G1"], k["P4"]), axis=1))
    assert np.allclose(c["G2"][0], k["P4"])
    assert np.any(np.all(np.isclose(c["G3"], k["P1"]), axis=1))
    assert np.allclose(c["G4"][0], k["P1"]) and np.any(np.all(np.isclose(c["G4"], k["P3"]), axis=1))
    assert np.allclose(c["G5"][-1], k["P3"]) and np.any(np.all(np.isclose(c["G5"], k["P2"]), axis=1))
    assert not p.degenerate_spine


def test_degenerate_spine_uses_p5_in_g2():
    m = scenes.masks()
    # A spine whose lowest point is next to its posterior end: P6 ~ P4.
    spine = np.zeros_like(m["spine"])
    pts = np.array([(320, 330), (980, 287), (985, 300), (330, 345)], np.int32)
    cv2.fillPoly(spine.view(np.uint8), [pts], 1)
    p = plan_masks(m["body"], m["ribs"], spine)
    assert p.degenerate_spine
    g2 = p.curves["G2"]
    # The chain runs from P4 to P5, not to P6: P5 is on it.
    assert np.any(np.all(np.isclose(g2, p.keypoints["P5"]), axis=1))
