"""The pure motion planner: resampling, bounded smoothing, saw depth, safe travel, the whole-job check."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from edge.cell.jobtypes import CurveJob, MotionJob, Segment
from edge.cell.motion import CURVES, MotionError, check_job, plan_motion, resample, smooth_within
from edge.config import MotionSection

M = MotionSection()


def _sample_curves(samples_dir, n=1):
    d = json.loads((samples_dir / f"sample_{n}" / "expected.json").read_text())
    return {k: np.array(v["base_mm"]) for k, v in d["curves"].items()}


def _dist_to_polyline(p, poly):
    a, b = poly[:-1], poly[1:]
    ab = b - a
    t = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12), 0, 1)
    return float(np.min(np.linalg.norm(a + t[:, None] * ab - p, axis=1)))


@pytest.mark.parametrize("n", [1, 2, 3])
def test_sample_plans_become_a_safe_job(samples_dir, n):
    curves = _sample_curves(samples_dir, n)
    job = plan_motion(curves, M, job_id=7)
    assert job.job_id == 7 and [c.curve for c in job.curves] == list(CURVES)
    cut_z = M.table_z_mm + M.cut_height_mm
    for c in job.curves:
        segs = c.segments
        assert not segs[0].saw_on and segs[0].z_mm == M.safe_z_mm  # approach above the carcass
        top = curves[c.curve][:, 2].max()
        assert not segs[1].saw_on and segs[1].z_mm == pytest.approx(top + M.plunge_clearance_mm)
        assert segs[2].saw_on and segs[2].z_mm == cut_z  # plunge to the table-referenced depth
        assert segs[-1 if c.curve != "G5" else -2].z_mm == M.safe_z_mm
        cut = [s for s in segs if s.saw_on and s.z_mm == cut_z]
        xy = np.array([[s.x_mm, s.y_mm] for s in cut])
        steps = np.linalg.norm(np.diff(xy, axis=0), axis=1)
        assert steps.max() <= M.spacing_mm + M.smooth_tolerance_mm * 2 + 1e-9
        planned = curves[c.curve][:, :2]
        assert max(_dist_to_polyline(p, planned) for p in xy) <= M.smooth_tolerance_mm + 1e-6
        assert np.allclose(xy[0], planned[0]) and np.allclose(xy[-1], planned[-1])
        assert min(s.z_mm for s in segs) >= M.table_z_mm + M.table_clearance_mm
    last = job.curves[-1].segments[-1]
    assert (last.x_mm, last.y_mm, last.z_mm, last.saw_on) == (M.park_x_mm, M.park_y_mm, M.safe_z_mm, False)


def test_start_position_rises_first(samples_dir):
    job = plan_motion(_sample_curves(samples_dir), M, 1, start_mm=(500.0, 400.0, 10.0))
    first = job.curves[0].segments[0]
    assert (first.x_mm, first.y_mm, first.z_mm, first.saw_on) == (500.0, 400.0, M.safe_z_mm, False)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(0, 500), st.floats(0, 500)), min_size=3, max_size=40),
       st.floats(0.0, 3.0), st.sampled_from([1, 3, 5, 9]))
def test_smoothing_never_exceeds_its_tolerance(points, tol, window):
    xy = np.array(points)
    out = smooth_within(xy, window, tol)
    assert np.all(np.linalg.norm(out - xy, axis=1) <= tol + 1e-9)
    assert np.array_equal(out[0], xy[0]) and np.array_equal(out[-1], xy[-1])


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(0, 500), st.floats(0, 500)), min_size=2, max_size=30), st.floats(0.5, 20))
def test_resampling_keeps_ends_and_spacing(points, spacing):
    xy = np.array(points)
    out = resample(xy, spacing)
    assert np.allclose(out[0], xy[0]) and np.allclose(out[-1], xy[-1])
    length = np.sum(np.linalg.norm(np.diff(xy, axis=0), axis=1))
    arc = np.linalg.norm(np.diff(out, axis=0), axis=1)
    assert np.all(arc <= spacing + 1e-6)
    # equal steps along the path (a chord cuts a corner, so only where the polyline runs straight: a single
    # segment); before, the check of equal steps could not fail
    if len(xy) == 2 and length > 0:
        assert np.ptp(arc) < 1e-6 * max(1.0, length)


def _shift(curves, dx=0.0, dz=0.0):
    return {k: v + np.array([dx, 0.0, dz]) for k, v in curves.items()}


def test_out_of_soft_limits_is_refused(samples_dir):
    with pytest.raises(MotionError) as e:
        plan_motion(_shift(_sample_curves(samples_dir), dx=900.0), M, 1)
    assert e.value.code == "motion_soft_limit" and "x=" in e.value.message


def test_mcu_limits_are_honoured_too(samples_dir):
    curves = _sample_curves(samples_dir)
    plan_motion(curves, M, 1, mcu_limits=((0, 3000), (0, 2000), (0, 500)))
    with pytest.raises(MotionError, match="y="):
        plan_motion(curves, M, 1, mcu_limits=((0, 3000), (0, 700), (0, 500)))


def test_a_tall_carcass_fails_the_safe_height(samples_dir):
    with pytest.raises(MotionError) as e:
        plan_motion(_shift(_sample_curves(samples_dir), dz=120.0), M, 1)
    assert e.value.code == "motion_safe_height"


@pytest.mark.parametrize("mutate, code", [
    (lambda c: {k: v for k, v in c.items() if k != "G4"}, "motion_curve_missing"),
    (lambda c: {**c, "G2": c["G2"][:1]}, "motion_curve_too_short"),
    (lambda c: {**c, "G2": c["G2"][:0]}, "motion_curve_too_short"),  # before: a ValueError from min() of nothing
    (lambda c: {**c, "G3": np.where(np.arange(len(c["G3"]))[:, None] == 5, np.nan, c["G3"])}, "motion_not_finite"),
])
def test_broken_plans_are_refused(samples_dir, mutate, code):
    with pytest.raises(MotionError) as e:
        plan_motion(mutate(_sample_curves(samples_dir)), M, 1)
    assert e.value.code == code


def test_a_hand_eye_that_flips_z_is_refused_not_cut_mirrored(sample_bundles):
    """A rigid hand-eye turned 180 degrees about y puts the carcass under the table; its 'surface top' then
    passes the safe-height check that the real carcass fails (before: accepted, travels 21 mm over meat)."""
    from edge.bundle import read_bundle
    from edge.planner import plan_bundle

    b = read_bundle(sample_bundles[0])
    flip = np.diag([-1.0, 1.0, -1.0, 1.0])
    flipped = replace(b, T_base_camera=flip @ b.T_base_camera)
    plan = plan_bundle(flipped, b.truth)
    between = replace(M, safe_z_mm=130.0)
    with pytest.raises(MotionError) as e:
        plan_motion(plan.curves_mm, between, 1, surface_top_mm=plan.surface_top_mm)
    assert e.value.code == "motion_carcass_below_table" and "handeye" in e.value.message


def test_the_planned_duration_times_each_segment_at_its_own_feed_and_its_slowest_axis():
    from edge.cell.motion import planned_duration_s

    job = _job((0, 0, 100, 250, False),     # the start: no time of its own
               (300, 0, 100, 250, False),   # 300 mm in x at 250: 1.2 s
               (300, 0, 0, 250, False),     # 100 mm down at 250 asked, z tops out at 100: 1.0 s (0.4 s without)
               (300, 40, 0, 20, True),      # 40 mm in y at 20: 2.0 s
               (300, 40, 0, 20, True))      # no length: no time
    assert planned_duration_s(job) == pytest.approx(1.2 + 0.4 + 2.0)
    assert planned_duration_s(job, (250.0, 250.0, 100.0)) == pytest.approx(1.2 + 1.0 + 2.0)
    diagonal = _job((0, 0, 0, 200, False), (300, 400, 0, 200, False))  # 500 mm; x at 0.6 of it, y at 0.8
    assert planned_duration_s(diagonal, (100.0, 250.0, 100.0)) == pytest.approx(500 / (100 / 0.6))


def test_a_healthy_job_of_short_curves_finishes_inside_its_deadline():
    """The simulated MCU with the default axes, five short curves: the time the cut is given must hold the
    time it takes (before: z's 100 mm/s was not in the plan, and the cut faulted cut_stalled at 21.3 s against
    an 18.5 s deadline)."""
    from edge.cell.motion import planned_duration_s
    from edge.config import CellSection
    from firmware_protocol.axes import DEFAULT_AXES
    from firmware_protocol.sim.core import McuCore, SimConfig
    from firmware_protocol.sim.replay import run_job

    curves = {g: np.array([[400.0 + 150 * k, 500.0, 20.0], [405.0 + 150 * k, 500.0, 20.0]])
              for k, g in enumerate(CURVES)}
    core = McuCore(SimConfig(), 0.0)
    job = plan_motion(curves, M, 1, start_mm=core.pos)
    took = run_job(core, job)[-1]["t_s"]
    planned = planned_duration_s(job, tuple(a.max_speed_mm_s for a in DEFAULT_AXES))
    c = CellSection()
    assert took < c.cut_deadline_factor * planned + c.cut_deadline_margin_s, (took, planned)
    assert took > c.cut_deadline_factor * planned_duration_s(job) + c.cut_deadline_margin_s  # as it was


def _job(*segs):
    return MotionJob(1, (CurveJob("G1", tuple(Segment(*s) for s in segs)),))


def test_check_job_catches_what_a_planner_bug_could_produce():
    ok = [(100, 100, 180, 100, False), (100, 100, 3, 20, True), (120, 100, 3, 40, True), (120, 100, 180, 20, True)]
    # (a hand-built job: approach, plunge, cut, retract)
    check_job(_job(*ok), M)
    cases = {
        "motion_below_table": [ok[0], (100, 100, 1.0, 20, True), *ok[2:]],
        "motion_feed_limit": [ok[0], ok[1], (120, 100, 3, M.max_cut_feed_mm_s + 10, True), ok[3]],
        "motion_unsafe_travel": [ok[0], ok[1], ok[2], ok[3], (300, 300, 50, 100, False), (300, 300, 180, 20, False)],
        "motion_not_finite": [ok[0], (float("inf"), 100, 3, 20, True), *ok[2:]],
    }
    for code, segs in cases.items():
        with pytest.raises(MotionError) as e:
            check_job(_job(*segs), M)
        assert e.value.code == code
    with pytest.raises(MotionError) as e:
        check_job(_job(*ok), replace(M, max_feed_mm_s=50.0))
    assert e.value.code == "motion_feed_limit"
    # the z soft limit, and the MCU's own lower limits (its handshake), are the job's too
    with pytest.raises(MotionError, match="z=") as e:
        check_job(_job(*ok), M, mcu_limits=((0, 3000), (0, 2000), (0, 150)))
    assert e.value.code == "motion_soft_limit"
    with pytest.raises(MotionError, match="x=") as e:
        check_job(_job(*ok), M, mcu_limits=((110, 3000), (0, 2000), (0, 500)))
    assert e.value.code == "motion_soft_limit"


@pytest.mark.parametrize("far", [1e13, 1.5e308])
def test_a_point_far_off_the_table_is_refused_before_anything_is_built(samples_dir, far):
    curves = _sample_curves(samples_dir)
    curves["G1"] = np.array([[100.0, 300.0, 50.0], [far, 300.0, 50.0], [-far, 300.0, 50.0]])
    with pytest.raises(MotionError) as e:  # before: 36 TiB asked for, or OverflowError from an infinite length
        plan_motion(curves, M, 1)
    assert e.value.code == "motion_soft_limit"


def test_a_curve_of_too_many_steps_is_refused_before_it_is_built(samples_dir):
    import time

    curves = _sample_curves(samples_dir)
    k = np.arange(20_000)
    curves["G1"] = np.column_stack([100.0 + k * 0.1, np.where(k % 2, 1400.0, 10.0), np.full(len(k), 50.0)])
    t0 = time.monotonic()
    with pytest.raises(MotionError) as e:  # before: 54 s and 3.3 GB of segments first
        plan_motion(curves, M, 1)
    assert e.value.code == "motion_too_many_segments" and time.monotonic() - t0 < 5


def test_the_vision_worker_plans_no_job_without_the_gantrys_position(samples_dir):
    import edge.cell.vision as vision
    from edge.config import CellConfig

    worker = vision.VisionWorker.__new__(vision.VisionWorker)  # only _plan's motion step is under test here
    worker.cfg = CellConfig()
    worker.masks = type("Masks", (), {"model": {}, "masks_for": lambda self, b: None})()
    plan = type("P", (), {"curves_mm": _sample_curves(samples_dir), "pixel": None})()
    real = vision.devices.plan
    vision.devices.plan = lambda bundle, masks: plan
    try:
        bundle = type("B", (), {"path": samples_dir / "sample_1"})()
        with pytest.raises(MotionError) as e:  # no status, no position: no first move
            worker._plan(bundle, 3, None, lambda job: job, None)
        assert e.value.code == "motion_unsafe_travel"
    finally:
        vision.devices.plan = real


def test_the_safe_height_clears_the_carcass_not_only_its_curves(sample_bundles):
    """The meat rises between the curves: on sample 1 the body's top is ~40 mm above the highest curve point.
    A safe height that clears the curves by the margin but not the carcass is refused (before: accepted,
    the saw-off travels passing 10 mm over the meat at the default, through it 20 mm lower)."""
    from edge.bundle import read_bundle
    from edge.planner import plan_bundle

    b = read_bundle(sample_bundles[0])
    plan = plan_bundle(b, b.truth)
    curve_top = max(float(c[:, 2].max()) for c in plan.curves_mm.values())
    assert plan.surface_top_mm > curve_top + 30.0  # ~110 against ~68 mm
    between = replace(M, safe_z_mm=130.0)  # clears 68 + 30, not 110 + 30
    plan_motion(plan.curves_mm, between, 1)  # the curves alone would pass
    with pytest.raises(MotionError) as e:
        plan_motion(plan.curves_mm, between, 1, surface_top_mm=plan.surface_top_mm)
    assert e.value.code == "motion_safe_height"
    plan_motion(plan.curves_mm, M, 1, surface_top_mm=plan.surface_top_mm)  # the default clears it
