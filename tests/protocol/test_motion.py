"""The simulated MCU's look-ahead planner: junction speeds, the passes, and the core running it."""

from __future__ import annotations

import math

import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from firmware_protocol import codec as c
from firmware_protocol.axes import DEFAULT_AXES as A
from firmware_protocol.job import CurveJob, MotionJob, Segment
from firmware_protocol.sim.core import McuCore, SimConfig
from firmware_protocol.sim.motion import (JUNCTION_DEVIATION_MM, Line, Profile, brake_pieces,
                                          chain_time_s, junction_speed, plan_chain)
from firmware_protocol.sim.replay import rest_to_rest_s, run_job

from .jobs import curve_of, five_curves

ACC = 2000.0        # X and Y path acceleration of the default axes, mm/s^2


def polyline(points, feed):
    return [Line.between(p, q, feed, A) for p, q in zip(points, points[1:])]


def straight(n, step_mm, feed, y=100.0):
    return polyline([(100.0 + step_mm * i, y, 50.0) for i in range(n + 1)], feed)


def test_straight_continuation_runs_at_the_feed():
    a, b = straight(2, 50.0, 120.0)
    assert junction_speed(a, b) == pytest.approx(120.0)
    exits = plan_chain([a, b], 0.0)
    assert exits[0] == pytest.approx(120.0) and exits[1] == 0.0


def test_a_right_angle_is_slowed_to_the_junction_limit():
    lines = polyline([(100.0, 100.0, 50.0), (200.0, 100.0, 50.0), (200.0, 200.0, 50.0)], 120.0)
    # GRBL: a circle tangent to both moves that stays JUNCTION_DEVIATION_MM from the corner has
    # radius d*sin(45)/(1-sin(45)) = d*(1+sqrt 2); its centripetal limit is sqrt(a*r)
    limit = math.sqrt(ACC * JUNCTION_DEVIATION_MM * (1 + math.sqrt(2)))
    assert junction_speed(*lines) == pytest.approx(limit)
    assert plan_chain(lines, 0.0)[0] == pytest.approx(limit)
    assert 5.0 < limit < 10.0
    # a sharper reversal is slower, a full one stops, a gentle bend is barely slowed
    back = polyline([(100.0, 100.0, 50.0), (200.0, 100.0, 50.0), (100.0, 101.0, 50.0)], 120.0)
    assert junction_speed(*back) < limit
    assert junction_speed(*polyline([(100.0, 100.0, 50.0), (200.0, 100.0, 50.0),
                                     (100.0, 100.0, 50.0)], 120.0)) == 0.0
    bend = polyline([(100.0, 100.0, 50.0), (102.0, 100.0, 50.0), (104.0, 100.02, 50.0)], 120.0)
    assert junction_speed(*bend) == pytest.approx(120.0)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(100, 400), st.floats(100, 400), st.floats(0, 100)),
                min_size=2, max_size=40),
       st.floats(1.0, 250.0), st.floats(0.0, 1.0))
# entering at exactly the speed that stops at the end: rounding once left 1.3e-6 mm/s
@example([(268.0, 238.75, 1.5), (352.0, 100.0, 24.36328125)], 125.0, 1.0)
def test_last_known_move_ends_at_rest_and_speeds_are_reachable(points, feed, entry_share):
    lines = [ln for ln in polyline(points, feed) if ln.length > 0.0]
    if not lines:
        return
    first = lines[0]
    v0 = entry_share * min(first.v_max, math.sqrt(2 * first.a * first.length))
    exits = plan_chain(lines, v0)
    assert exits[-1] == 0.0
    entries = [v0] + exits[:-1]
    for line, vin, vout in zip(lines, entries, exits):
        assert vout <= line.v_max + 1e-9
        assert vout ** 2 <= vin ** 2 + 2 * line.a * line.length + 1e-6     # no faster than a allows
    for i in range(len(lines) - 1):
        assert exits[i] <= junction_speed(lines[i], lines[i + 1]) + 1e-9
    # from anywhere, braking at full rate stops within the known moves
    pieces = brake_pieces(lines, v0)
    assert not pieces or pieces[-1][0].v1 == pytest.approx(0.0, abs=1e-6)


def test_a_long_polyline_of_2mm_segments_reaches_the_feed():
    lines = straight(200, 2.0, 120.0)
    exits = plan_chain(lines, 0.0)
    assert max(exits) == pytest.approx(120.0)
    entries = [0.0] + exits[:-1]
    peaks = [Profile.plan(ln, a, b).vp for ln, a, b in zip(lines, entries, exits)]
    assert max(peaks) == pytest.approx(120.0)
    # 400 mm: 3.6 mm to accelerate, 3.6 mm to brake, the rest at the feed
    assert chain_time_s(lines) == pytest.approx(2 * 120.0 / ACC + (400.0 - 120.0 ** 2 / ACC) / 120.0)


def test_an_l_shaped_polyline_takes_the_hand_computed_time():
    v, d = 100.0, 2.0
    pts = [(100.0 + d * i, 100.0, 50.0) for i in range(51)]
    pts += [(200.0, 100.0 + d * i, 50.0) for i in range(1, 51)]
    vj = math.sqrt(ACC * JUNCTION_DEVIATION_MM * (1 + math.sqrt(2)))
    # each 100 mm leg: 0 -> v, cruise, v -> vj (and the mirror image for the second leg)
    t_leg = v / ACC + (v - vj) / ACC + (100.0 - v * v / (2 * ACC) - (v * v - vj * vj) / (2 * ACC)) / v
    assert chain_time_s(polyline(pts, v)) == pytest.approx(2 * t_leg, rel=1e-9)
    rest_to_rest = 100 * (2 * math.sqrt(d / ACC))     # the old planner: every 2 mm from rest
    assert 2 * t_leg < rest_to_rest / 2


# ---------------------------------------------------------------- the core running the planner


def _run(msgs, *, stop_at_s=None, dt=0.0005, limit_s=20.0, **cfg):
    """Feed a job as the host would (in order, within free slots) and run it on simulated time."""
    log = []
    core = McuCore(SimConfig(boot_id="C0FFEE01", saw_spinup_s=0.0, **cfg), 0.0,
                   lambda r: log.append(r | {"t": core.last_now}))
    for m in (c.Hello(1, 1), c.Clear()):
        core.on_line(c.encode(0, m)[:-1], 0.0)
    pending, seq, now, speeds = list(msgs), 1, 0.0, []
    while now < limit_s:
        while pending and core.free > 0:
            core.on_line(c.encode(seq, pending.pop(0))[:-1], now)
            seq += 1
        core.on_line(c.encode(0, c.Heartbeat())[:-1], now)
        if stop_at_s is not None and now >= stop_at_s:
            stop_at_s = None
            core.on_line(c.encode(0, c.Stop())[:-1], now)
            speeds.append(("stop", now, core.pos))
        now += dt
        core.tick(now)
        core.take_output()
        if core.move is not None:
            speeds.append((core.seg_info, now, core.move.speed(core.move_t)))
        if core.state != "running" and not pending:
            break
    return core, log, speeds, now


def _job(curves):
    msgs = [c.JobBegin(9, len(curves))]
    for name, segs in curves:
        msgs.append(c.CurveBegin(name, len(segs)))
        for i, (p, feed, saw) in enumerate(segs):
            msgs.append(c.Seg(name, i, *A.to_counts(p), round(feed * 1000), saw))
        msgs.append(c.CurveEnd(name))
    return five_curves(msgs + [c.JobEnd(9)])


def test_the_core_runs_a_streamed_polyline_in_the_planned_time():
    pts = [(100.0 + 2.0 * i, 100.0, 50.0) for i in range(101)]
    segs = [(p, 120.0, False) for p in pts]            # the first one: to where it already is
    core, log, speeds, _ = _run(_job([("G1", segs)]), home_mm=pts[0])
    log = curve_of(log)
    assert [r["segment"] for r in log] == list(range(101)) and core.done
    t = log[-1]["t"] - log[0]["t"]
    # the host keeps only 32 slots ahead, far more than the 3.6 mm needed to brake from 120 mm/s
    assert t == pytest.approx(chain_time_s(polyline(pts, 120.0)), abs=0.002)
    assert max(v for *_, v in speeds) == pytest.approx(120.0)


def test_saw_changes_and_curve_ends_stop_the_machine():
    a, b, e = (100.0, 100.0, 50.0), (150.0, 100.0, 50.0), (200.0, 100.0, 50.0)
    one_curve = _job([("G1", [(a, 100.0, False), (b, 100.0, False), (e, 100.0, True)])])
    two_curves = _job([("G1", [(a, 100.0, False), (b, 100.0, False)]), ("G2", [(e, 100.0, False)])])
    through = _job([("G1", [(a, 100.0, False), (b, 100.0, False), (e, 100.0, False)])])
    times = {}
    for name, msgs in (("saw", one_curve), ("curves", two_curves), ("through", through)):
        _, log, speeds, _ = _run(msgs, home_mm=a)
        log = [r for r in log if r["curve"] in ("G1", "G2")]     # not the curves that complete the job
        times[name] = log[-1]["t"] - log[0]["t"]
        at_b = [v for info, _, v in speeds if info is not None and info != "stop" and info[1] == 1]
        if name == "through":
            assert max(at_b) == pytest.approx(100.0)
        else:
            assert at_b[-1] < 2.0                      # came to rest at b
    rest = 2 * chain_time_s(polyline([a, b], 100.0))
    assert times["saw"] == pytest.approx(rest, abs=0.003)
    assert times["curves"] == pytest.approx(rest, abs=0.003)
    assert times["through"] == pytest.approx(chain_time_s(polyline([a, b, e], 100.0)), abs=0.003)
    assert times["through"] < rest - 0.04


def test_stop_at_speed_brakes_along_the_path_at_full_deceleration():
    pts = [(100.0 + 2.0 * i, 100.0, 50.0) for i in range(201)]
    core, log, speeds, now = _run(_job([("G1", [(p, 120.0, False) for p in pts])]),
                                  home_mm=pts[0], stop_at_s=1.0)
    assert core.state == "stopped" and not core.saw_on and not core.done
    (_, t_stop, p_stop), = [s for s in speeds if s[0] == "stop"]
    travelled = core.pos[0] - p_stop[0]
    # at the feed when stopped: v^2/2a = 3.6 mm, through the segment ends on the way
    assert travelled == pytest.approx(120.0 ** 2 / (2 * ACC), abs=0.01)
    assert core.pos[1:] == pytest.approx((100.0, 50.0))
    assert now - t_stop <= 120.0 / ACC + 0.002          # v/a, well inside one status period
    passed = [r for r in log if r["t"] > t_stop]
    assert [r["segment"] for r in log] == list(range(len(log)))   # in order, once
    assert 1 <= len(passed) <= 2 and all(not r["saw_on"] for r in passed)
    assert log[-1]["x_mm"] <= core.pos[0] < log[-1]["x_mm"] + 2.0


def test_stall_freezes_halfway_through_its_segment():
    pts = [(100.0 + 2.0 * i, 100.0, 50.0) for i in range(50)]
    core, log, _, _ = _run(_job([("G1", [(p, 120.0, False) for p in pts])]),
                           home_mm=pts[0], stall_at_segment=20)
    assert (core.state, core.fault) == ("fault", "stall") and len(log) == 20
    assert core.pos[0] == pytest.approx(pts[20][0] - 1.0)


def test_replay_runs_a_job_in_process_and_rest_to_rest_is_the_sum_of_single_moves():
    pts = [(100.0 + 2.0 * i, 100.0, 50.0) for i in range(51)]
    job = MotionJob(4, (CurveJob("G1", tuple(Segment(*p, 120.0, False) for p in pts)),))
    core = McuCore(SimConfig(boot_id="C0FFEE01", home_mm=pts[0]), 0.0)
    log = curve_of(run_job(core, five_curves(job), dt_s=0.0005))
    assert [r["segment"] for r in log] == list(range(51)) and core.done
    assert log[-1]["t_s"] == pytest.approx(chain_time_s(polyline(pts, 120.0)), abs=0.002)
    # rest to rest: 50 triangles of 2 mm at 2000 mm/s^2 (never reaching 120 mm/s), 2*sqrt(d/a) each
    assert rest_to_rest_s(job, A, pts[0], 0.3) == pytest.approx(50 * 2 * math.sqrt(2.0 / ACC))
    with pytest.raises(ValueError):
        run_job(McuCore(SimConfig(time_scale=2.0), 0.0), job)


def test_a_move_is_held_to_each_axis_speed_and_acceleration():
    """The MCU's per-axis limits (what makes the cell's z moves slower than their feed): straight down at
    250 mm/s asked runs at z's 100; a 3-4-5 diagonal in xy runs at x's limit over its share of the path."""
    down = Line.between((100.0, 100.0, 200.0), (100.0, 100.0, 100.0), 250.0, A)
    assert down.v_max == pytest.approx(A.z.max_speed_mm_s) and down.a == pytest.approx(A.z.max_accel_mm_s2)
    diag = Line.between((0.0, 0.0, 50.0), (300.0, 400.0, 50.0), 1000.0, A)
    assert diag.v_max == pytest.approx(min(A.x.max_speed_mm_s / 0.6, A.y.max_speed_mm_s / 0.8))
    assert diag.a == pytest.approx(min(A.x.max_accel_mm_s2 / 0.6, A.y.max_accel_mm_s2 / 0.8))
    # and the time: 100 mm at 100 mm/s with 1000 mm/s^2 ramps at both ends, from rest to rest
    v, acc = A.z.max_speed_mm_s, A.z.max_accel_mm_s2
    ramp = v / acc
    assert chain_time_s([down]) == pytest.approx(2 * ramp + (100.0 - v * ramp) / v, rel=1e-3)
