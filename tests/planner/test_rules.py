"""CUTTING.md v2 rule by rule, on masks whose answer is known by construction."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from edge.errors import PlanError
from edge.planner import plan_masks
from edge.planner.closing import ellipse_size
from edge.planner.curves import chain_avoiding, chain_lower, densify, ray_to_edge
from edge.planner.extremes import (carcass_normal, corner_point, hind_leg_notch, region_frame, spine_axis,
                                   touch_point)
from edge.planner.regions import clean_and_check, fill_holes, join_spine, largest_component, orientation_flips

from . import scenes


def rect_mask(cx, cy, w, h, angle_deg, shape=(400, 400)):
    m = np.zeros(shape, np.uint8)
    box = cv2.boxPoints(((cx, cy), (w, h), angle_deg))
    cv2.fillPoly(m, [np.round(box).astype(np.int32)], 1)
    return m


def _plan(m):
    return plan_masks(m["body"], m["ribs"], m["spine"])


def _code(m) -> str:
    with pytest.raises(PlanError) as e:
        _plan(m)
    return e.value.code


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


def _largest_by_labels(m):
    n, labels, stats, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
    areas = stats[1:, cv2.CC_STAT_AREA]
    best = [lab + 1 for lab in np.flatnonzero(areas == areas.max())]
    return (labels == min(best, key=lambda lab: int(np.argmax(labels.ravel() == lab)))).astype(np.uint8)


@pytest.mark.parametrize("seed", range(8))
def test_largest_component_on_the_box_equals_labelling_the_whole_image(seed):
    rng = np.random.default_rng(seed)
    m = cv2.dilate((rng.random((90, 120)) < 0.01 * (seed + 1)).astype(np.uint8), np.ones((5, 5), np.uint8))
    if seed % 2:
        m[:, :3] = 1  # touching the border
    if seed == 3:
        m = cv2.dilate(m, np.ones((25, 25), np.uint8))  # one component
    assert np.array_equal(largest_component(m), _largest_by_labels(m))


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




def _spine_columns(m):
    cols = np.flatnonzero(m["spine"].any(axis=0))
    return int(cols[0]), int(cols[-1])


def test_joined_spine_keeps_p4_and_p5_across_a_narrow_gap():
    m = scenes.masks()
    whole = _plan(m)
    u0, u1 = _spine_columns(m)
    for gap_at in (u0 + 90, u1 - 90):  # a break near either end leaves a piece of >= 10 %
        broken = dict(m, spine=m["spine"].copy())
        broken["spine"][:, gap_at:gap_at + 6] = False  # 6 px, well inside the 37 px ellipse
        p = _plan(broken)
        for k in ("P4", "P5", "P6"):
            assert np.hypot(*np.subtract(p.keypoints[k], whole.keypoints[k])) <= 1.0, (gap_at, k)


def test_a_gap_wider_than_the_ellipse_leaves_the_largest_piece():
    # The spec's known limit: such a break moves P4 by the missing piece.
    m = scenes.masks()
    u0, _ = _spine_columns(m)
    k = ellipse_size(int(np.ptp(np.flatnonzero(m["body"].any(axis=0)))))
    spine = m["spine"].copy()
    spine[:, u0 + 80:u0 + 80 + k + 4] = False
    s = join_spine(spine.view(np.uint8), int(np.ptp(np.flatnonzero(m["body"].any(axis=0)))))
    assert not s[:, :u0 + 80].any() and s[:, u0 + 80 + k + 4:].any()


def test_spine_chips_are_dropped_not_joined():
    m = scenes.masks()
    whole = _plan(m)
    u0, _ = _spine_columns(m)
    area = int(m["spine"].sum())
    p4 = np.array(whole.keypoints["P4"])
    v = int(p4[1])
    for share, joined in ((0.08, False), (0.12, True)):
        spine = m["spine"].copy()
        side = int(math.ceil(math.sqrt(share * area)))
        spine[v - side // 2:v - side // 2 + side, u0 - 6 - side:u0 - 6] = True  # 6 px left of the spine's end
        p = _plan(dict(m, spine=spine))
        moved = p4[0] - p.keypoints["P4"][0]
        assert (moved > side) if joined else (moved == 0.0), share


def test_the_closing_size_follows_the_body_length():
    assert ellipse_size(0) == 3 and ellipse_size(60) == 3 and ellipse_size(100) == 5
    assert ellipse_size(530) == 27 and ellipse_size(1600) == 81 and ellipse_size(700) == 35


# ---------------------------------------------------------------- implausible


def test_missing_regions_are_named_body_ribs_spine():
    m = scenes.masks()
    none = np.zeros_like(m["body"])
    assert _code(dict(m, body=none, ribs=none)) == "region_missing"
    for name in ("body", "ribs", "spine"):
        with pytest.raises(PlanError) as e:
            _plan(dict(m, **{name: none}))
        assert e.value.code == "region_missing" and name in e.value.message


def test_region_under_two_percent_of_body_is_implausible():
    m = scenes.masks()
    body_area = m["body"].sum()
    ribs = np.zeros_like(m["ribs"])
    side = int(math.sqrt(0.019 * body_area))
    ribs[360:360 + side, 700:700 + side] = True
    assert _code(dict(m, ribs=ribs)) == "region_too_small"
    side = int(math.sqrt(0.021 * body_area)) + 1
    ribs[360:360 + side, 700:700 + side] = True
    _plan(dict(m, ribs=ribs))  # just above: plausible


def _spine_out_of_body(m):
    spine = m["spine"].copy()
    rows = np.flatnonzero(spine.any(axis=1))
    cols = np.flatnonzero(spine.any(axis=0))
    extra = int(0.15 * spine.sum() / len(cols)) + 1
    spine[rows[0] - extra - 20:rows[0] + 1, cols[0]:cols[-1] + 1] = True  # ~15 % of it above the body
    return spine


def test_region_more_than_ten_percent_outside_body_is_implausible():
    m = scenes.masks()
    assert _code(dict(m, spine=_spine_out_of_body(m))) == "region_outside_body"


def test_codes_come_in_the_spec_order_ribs_before_spine():
    m = scenes.masks()
    tiny = np.zeros_like(m["ribs"])
    tiny[360:370, 700:710] = True
    tiny_spine = np.zeros_like(m["spine"])
    tiny_spine[310:320, 700:710] = True
    out = _spine_out_of_body(m)
    # too small (spine) before outside the body (spine), whichever region
    with pytest.raises(PlanError) as e:
        _plan(dict(m, ribs=tiny, spine=tiny_spine))
    assert e.value.code == "region_too_small" and "ribs" in e.value.message
    with pytest.raises(PlanError) as e:
        _plan(dict(m, spine=tiny_spine))
    assert "spine" in e.value.message
    ribs_out = np.roll(m["ribs"], -200, axis=0)
    assert _code(dict(m, ribs=ribs_out, spine=tiny_spine)) == "region_too_small"
    with pytest.raises(PlanError) as e:
        _plan(dict(m, ribs=ribs_out, spine=out))
    assert e.value.code == "region_outside_body" and "ribs" in e.value.message
    # a carcass across the table, with its regions outside the body: the region codes first
    across = scenes.masks(angle_deg=60, scale=0.8)
    assert _code(across) == "carcass_across_table"
    assert _code(dict(across, spine=np.roll(across["spine"], 120, axis=1))) == "region_outside_body"


def _thin_body(spine_rows: int):
    """A body one pixel long (L = 1: no column in the notch window) with 2 x 2 ribs and a spine."""
    body = np.zeros((120, 40), bool)
    body[10:110, 20:22] = True
    ribs = np.zeros_like(body)
    ribs[80:82, 20:22] = True
    spine = np.zeros_like(body)
    spine[20:20 + spine_rows, 20:22] = True
    return {"body": body, "ribs": ribs, "spine": spine}


def test_no_notch_and_across_the_table_before_it():
    assert _code(_thin_body(2)) == "no_notch"  # a square spine: α = 0, along the table
    assert _code(_thin_body(10)) == "carcass_across_table"  # the same with an upright spine


@pytest.mark.parametrize("angle", [-40.0, -20.0, 0.0, 12.0, 40.0])
def test_alpha_is_the_spines_principal_axis(angle):
    assert abs(math.degrees(spine_axis(rect_mask(200, 200, 240, 60, angle))) - angle) < 0.5


def test_alpha_at_exactly_45_degrees_folds_to_plus_45_and_beyond_is_across_the_table():
    diagonal = np.eye(60, dtype=np.uint8)  # μ20 = μ02, μ11 > 0: exactly +45°
    assert spine_axis(diagonal) == math.pi / 4
    assert spine_axis(np.ascontiguousarray(diagonal[:, ::-1])) == math.pi / 4  # exactly -45° folds to +45°
    for angle in (50.0, -50.0, 89.0, 90.0):
        with pytest.raises(PlanError) as e:
            spine_axis(rect_mask(200, 200, 240, 60, angle))
        assert e.value.code == "carcass_across_table"


def test_one_frame_serves_both_regions():
    m = scenes.masks(angle_deg=12.0)
    p = _plan(m)
    assert abs(p.alpha_deg - math.degrees(spine_axis(m["spine"].view(np.uint8)))) < 1e-9


# ---------------------------------------------------------------- orientation


@pytest.mark.parametrize("fv,fh", [(False, False), (True, False), (False, True), (True, True)])
def test_flips_are_read_from_centroids(fv, fh):
    m = scenes.masks(flip_v=fv, flip_h=fh)
    r = clean_and_check(*(m[k].view(np.uint8) for k in ("body", "ribs", "spine")))
    assert orientation_flips(r) == (fv, fh)
    assert plan_masks(m["body"], m["ribs"], m["spine"]).orientation.to_json() == {"flip_vertical": fv, "flip_horizontal": fh}


# ---------------------------------------------------------------- touch and corner points


def _rectangle():
    m = np.zeros((100, 200), np.uint8)
    m[20:61, 30:171] = 1
    return m


def test_touch_points_are_the_middle_of_a_flat_side():
    # The left side also holds the contour's first point (t = 0): the mean is circular.
    f = region_frame(_rectangle(), 0.0)
    assert tuple(f.contour[touch_point(f, -1)]) == (30.0, 40.0)
    assert tuple(f.contour[touch_point(f, +1)]) == (170.0, 40.0)


def test_a_one_pixel_bump_does_not_slide_the_touch_point_along_the_side():
    m = _rectangle()
    m[21, 171] = 1  # the single extreme pixel is now at the side's top end
    f = region_frame(m, 0.0)
    p = f.contour[touch_point(f, +1)]
    assert p[0] in (170.0, 171.0) and abs(p[1] - 40.0) <= 2.0


def test_touch_point_of_a_tilted_rectangle_is_the_middle_of_its_end():
    angle = 15.0
    m = rect_mask(200, 200, 240, 80, angle)
    f = region_frame(m, math.radians(angle))
    a = math.radians(angle)
    along, across = np.array([math.cos(a), math.sin(a)]), np.array([-math.sin(a), math.cos(a)])
    for side in (-1, +1):
        d = f.contour[touch_point(f, side)] - 200.0
        assert abs(d @ along - side * 120) < 1.5 and abs(d @ across) < 3.0


def test_corner_point_is_the_contour_point_nearest_the_ventral_anterior_corner():
    f = region_frame(_rectangle(), 0.0)
    assert tuple(f.contour[corner_point(f)]) == (170.0, 60.0)
    a = math.radians(10.0)
    m = rect_mask(200, 200, 240, 80, 10.0)
    f = region_frame(m, a)
    corner = np.array([200.0, 200.0]) + 120 * np.array([math.cos(a), math.sin(a)]) + 40 * carcass_normal(a)
    assert np.hypot(*(f.contour[corner_point(f)] - corner)) < 2.0


def test_corner_tie_goes_to_the_first_point_in_contour_order():
    m = _rectangle()
    m[60, 170] = 0  # (169, 60) and (170, 59) are both 1 px from the corner (170, 60)
    f = region_frame(m, 0.0)
    c = [tuple(p) for p in f.contour]
    assert corner_point(f) == min(c.index((169.0, 60.0)), c.index((170.0, 59.0)))


def test_arc_length_counts_the_closing_segment():
    f = region_frame(_rectangle(), 0.0)
    assert abs(f.own.sum() - 2 * (140 + 40)) < 1e-9
    assert f.theta[0] == 0.0 and f.theta[-1] < 2 * math.pi


def test_normal_points_to_the_belly_across_the_carcass():
    for deg in (-40, -10, 0, 10, 45):
        a = math.radians(deg)
        n = carcass_normal(a)
        assert n[1] > 0 and abs(np.linalg.norm(n) - 1) < 1e-12
        assert abs(n @ [math.cos(a), math.sin(a)]) < 1e-12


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


def test_ray_samples_are_computed_from_the_start_not_accumulated():
    body = np.zeros((400, 400), np.uint8)
    cv2.circle(body, (200, 200), 150, 1, -1)
    a, d = np.array([200.0, 200.0]), np.array([3.0, 7.0])
    end = ray_to_edge(body, a, d)
    unit = d / np.hypot(*d)
    t = np.hypot(*(end - a))
    assert abs(t * 2 - round(t * 2)) < 1e-9  # on the grid 1, 1.5, 2, ...
    assert np.array_equal(end, a + round(t * 2) / 2 * unit)
    nxt = a + (round(t * 2) / 2 + 0.5) * unit
    assert body[int(np.floor(nxt[1] + 0.5)), int(np.floor(nxt[0] + 0.5))] == 0


def test_ray_stops_before_spine_and_returns_start_when_first_sample_is_out():
    body = np.ones((100, 100), np.uint8)
    spine = np.zeros_like(body)
    spine[:20, :] = 1
    end = ray_to_edge(body, np.array([50.0, 60.0]), np.array([0.0, -1.0]), stop01=spine)
    assert end[1] == 19.5  # 19.5 rounds half up to row 20 (not spine); 19.0 is spine
    start = np.array([50.0, 20.0])  # first sample 19.0 is already spine
    assert np.array_equal(ray_to_edge(body, start, np.array([0.0, -1.0]), stop01=spine), start)


def test_ray_off_the_image_is_outside_and_a_zero_direction_gives_the_start():
    body = np.ones((10, 10), np.uint8)
    assert tuple(ray_to_edge(body, np.array([5.0, 5.0]), np.array([1.0, 0.0]))) == (9.0, 5.0)
    assert tuple(ray_to_edge(body, np.array([5.0, 5.0]), np.array([0.0, 0.0]))) == (5.0, 5.0)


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


def test_lower_chain_is_ventral_in_the_carcass_frame():
    # A bar tilted 30°: by image rows the path round the far (low) end looks lower;
    # in the carcass frame the ventral side is the one with the larger v'.
    a = math.radians(30.0)
    m = rect_mask(200, 200, 300, 40, 30.0)
    f = region_frame(m, a)
    i4, i6 = touch_point(f, -1), corner_point(f)
    path = chain_lower(f.contour, f.v, i4, i6)
    centre = np.array([200.0, 200.0])
    v_path = (path - centre) @ carcass_normal(a)
    assert v_path.mean() > 0 and np.all(v_path > -3.0)


def test_g2_takes_the_ventral_path_on_a_tilted_carcass():
    for angle in (-25.0, -12.0, 12.0, 25.0):
        m = scenes.masks(angle_deg=angle)
        p = _plan(m)
        f = region_frame(m["spine"].view(np.uint8), math.radians(p.alpha_deg))
        middle = np.abs(f.u) < 2.0  # across the middle of the spine
        dorsal = f.contour[middle][np.argmin(f.v[middle])]
        ventral = f.contour[middle][np.argmax(f.v[middle])]
        g2 = p.curves["G2"]
        assert np.any(np.all(g2 == ventral, axis=1)), angle
        assert not np.any(np.hypot(*(g2 - dorsal).T) < 5.0), angle


# ---------------------------------------------------------------- curves


def test_curves_follow_the_table():
    m = scenes.masks()
    p = _plan(m)
    k, c = p.keypoints, p.curves
    assert np.allclose(c["G1"][0], k["P7"]) and np.any(np.all(np.isclose(c["G1"], k["P4"]), axis=1))
    assert np.allclose(c["G2"][0], k["P4"]) and np.any(np.all(np.isclose(c["G2"], k["P6"]), axis=1))
    assert np.any(np.all(np.isclose(c["G3"], k["P1"]), axis=1))
    assert np.allclose(c["G4"][0], k["P1"]) and np.any(np.all(np.isclose(c["G4"], k["P3"]), axis=1))
    assert np.allclose(c["G5"][-1], k["P3"]) and np.any(np.all(np.isclose(c["G5"], k["P2"]), axis=1))


@pytest.mark.parametrize("angle", [-20.0, 0.0, 14.0])
def test_g3_and_g5_cross_the_carcass_along_n(angle):
    m = scenes.masks(angle_deg=angle)
    p = _plan(m)
    n = carcass_normal(math.radians(p.alpha_deg))
    for curve, key in (("G3", "P1"), ("G5", "P2")):
        c = p.curves[curve]
        rise = np.asarray(p.keypoints[key]) - c[0]  # from E_S(P, -n) down to P: along +n
        assert np.hypot(*rise) > 5 and np.allclose(rise / np.hypot(*rise), n, atol=1e-9), curve
    g3_end = p.curves["G3"][-1] - np.asarray(p.keypoints["P1"])
    assert np.allclose(g3_end / np.hypot(*g3_end), n, atol=1e-9)


def test_p6_is_at_the_spines_far_end_even_when_its_lowest_pixel_is_not():
    # v1's degenerate case: a spine whose lowest pixel sits by its posterior end.
    m = scenes.masks()
    spine = np.zeros_like(m["spine"])
    cv2.fillPoly(spine.view(np.uint8), [np.array([(320, 330), (980, 287), (985, 300), (330, 345)], np.int32)], 1)
    p = _plan(dict(m, spine=spine))
    assert p.keypoints["P6"][0] > 960 and np.hypot(*np.subtract(p.keypoints["P6"], p.keypoints["P5"])) < 20


def test_a_speckled_mask_is_refused_promptly():
    """Hundreds of thousands of one-pixel pieces, all tied for largest: one pass to break the tie, not one per piece."""
    import threading

    speck = np.zeros((720, 1280), bool)
    speck[::2, ::2] = True
    got = []

    def plan():
        try:
            plan_masks(speck, speck, speck)
        except PlanError as e:
            got.append(e.code)

    t = threading.Thread(target=plan, daemon=True)
    t.start()
    t.join(60)  # a hang guard, not a timing: it takes well under a second; before, minutes
    assert not t.is_alive() and got, "the planner did not come back from a speckled mask"


@pytest.mark.parametrize("dtype_mask", [
    lambda b: np.where(b, "x", ""),             # text: '' would read as in
    lambda b: b.view(np.dtype("V1")),           # raw bytes: no comparison with 0
])
def test_masks_that_hold_no_numbers_are_refused(dtype_mask):
    m = scenes.masks()
    with pytest.raises(PlanError) as e:
        plan_masks(dtype_mask(m["body"]), m["ribs"], m["spine"])
    assert e.value.code == "mask_shape_mismatch"


def test_a_piece_of_exactly_a_tenth_of_the_largest_is_joined_and_one_pixel_less_is_not():
    """The spec's "at least 10 %", at its edge: a piece of exactly a tenth of the largest is kept, one pixel
    fewer dropped (a strict inequality would drop the first)."""
    spine = np.zeros((200, 400), np.uint8)
    spine[90:110, 20:220] = 1          # 4 000 px
    spine[95:115, 230:250] = 1         # 400 px: exactly a tenth, 10 px to the right
    kept = join_spine(spine, 400)
    assert kept[100, 240] and kept[100, 225]  # joined across the gap
    fewer = spine.copy()
    fewer[95, 230] = 0                 # 399 px
    assert not join_spine(fewer, 400)[100, 240]


def test_a_hole_in_the_body_never_stops_a_ray():
    """A few missed pixels inside the meat (a network miss, a glint): the regions are filled before the rays
    march, so the plan is the filled masks' plan (before it was tested only that fill_holes fills)."""
    m = scenes.masks()
    whole = _plan(m)
    g4, p3 = whole.curves["G4"], np.array(whole.keypoints["P3"])
    u, v = (p3 + 0.5 * (g4[-1] - p3)).round().astype(int)  # on G4's ray, halfway to the outline
    holed = dict(m, body=m["body"].copy())
    holed["body"][v - 3:v + 3, u - 3:u + 3] = False
    p = _plan(holed)
    for name in ("G1", "G3", "G4", "G5"):
        assert np.allclose(p.curves[name], whole.curves[name]), name


def test_a_tie_of_largest_pieces_goes_to_the_first_in_raster_order_not_opencvs_first_label():
    """Two equal blobs; the one whose first pixel comes first in raster order (row 0, further right) is not
    the one OpenCV labels first (it labels block by block). The spec's tie rule keeps the raster-first."""
    m = np.zeros((40, 60), np.uint8)
    m[1:11, 2:12] = 1   # 100 px, first pixel at row 1
    m[0:10, 40:50] = 1  # 100 px, first pixel at row 0: first in raster order
    kept = largest_component(m)
    assert kept[0, 40] and not kept[1, 2]
