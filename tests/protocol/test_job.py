"""Axis units and host-side job checks."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from firmware_protocol import codec as c
from firmware_protocol.axes import DEFAULT_AXES, Axes
from firmware_protocol.errors import McuError
from firmware_protocol.job import (CurveJob, MotionJob, Segment, job_from_curves, job_messages,
                                   validate_job)

from .jobs import five_curves

A = DEFAULT_AXES


def test_lead_screw_relation():
    x = A.x
    # one motor revolution (q = 2*pi) moves the lead d
    assert math.isclose(x.mm_from_angle(2 * math.pi), x.lead_mm)
    assert x.counts(x.lead_mm) == x.counts_per_rev
    assert math.isclose(x.angle_from_mm(x.lead_mm / 4), math.pi / 2)


@given(st.floats(-60.0, 500.0))
def test_counts_round_trip_within_half_a_count(z_mm):
    z = A.z
    assert abs(z.mm(z.counts(z_mm)) - z_mm) <= z.mm_per_count / 2 + 1e-9


def test_axes_survive_the_info_frame():
    info = c.Info(1, 3, 32, 1000, 100, "C0FFEE01", **A.info_fields())
    back = A.with_info(c.decode(c.encode(0, info)[:-1]).msg)
    for a, b in zip(A, back):
        assert (a.lead_mm, a.counts_per_rev) == (b.lead_mm, b.counts_per_rev)
        assert math.isclose(a.min_mm, b.min_mm, abs_tol=1e-9)
        assert math.isclose(a.max_mm, b.max_mm, abs_tol=1e-9)


@pytest.mark.parametrize("counts_per_rev, lead_um, travel", [(25600, 5000, 3148800), (12800, 5000, 1234567),
                                                              (51200, 10000, 2999999)])
def test_a_target_at_the_mcus_own_soft_limit_is_taken(counts_per_rev, lead_um, travel):
    """The INFO's limits are counts; mm and back had lost one, refusing a target the MCU takes."""
    fields = {**A.info_fields(), "x_counts_per_rev": counts_per_rev, "x_lead_um": lead_um, "x_min": 0,
              "x_max": travel}
    axes = A.with_info(c.Info(1, 3, 32, 1000, 100, "C0FFEE01", **fields))
    assert (axes.x.min_counts, axes.x.max_counts) == (0, travel)
    edge_mm = axes.x.mm(travel)
    assert axes.x.counts(edge_mm) == travel
    job = MotionJob(1, tuple(CurveJob(n, (Segment(edge_mm, 100.0, 50.0, 40.0, False),))
                             for n in ("G1", "G2", "G3", "G4", "G5")))
    validate_job(job, axes)  # before: job_rejected, "outside soft limits [0.000, 615.000] mm" at 615.000
    beyond = MotionJob(1, tuple(CurveJob(n, (Segment(axes.x.mm(travel + 1), 100.0, 50.0, 40.0, False),))
                                for n in ("G1", "G2", "G3", "G4", "G5")))
    with pytest.raises(McuError, match="soft limits"):
        validate_job(beyond, axes)


def _job(*segs, curve="G1", job_id=1):
    return MotionJob(job_id, (CurveJob(curve, tuple(segs)),))


OK = Segment(100.0, 200.0, 50.0, 40.0, True)


@pytest.mark.parametrize("job, words", [
    (_job(Segment(math.nan, 0, 0, 10, True)), "finite"),
    (_job(Segment(0, math.inf, 0, 10, True)), "finite"),
    (_job(Segment(3000.1, 0, 0, 10, True)), "soft limits"),
    (_job(Segment(1e308, 0, 0, 10, True)), "soft limits"),  # finite, but no count holds it: not OverflowError
    (_job(Segment(0, -1.7e308, 0, 10, True)), "soft limits"),
    (_job(Segment(10, 10, -61, 10, True)), "soft limits"),
    (_job(Segment(10, 10, 10, 0.0, True)), "feed"),
    (_job(Segment(10, 10, 10, 251.0, True)), "feed"),
    (_job(Segment(10, 10, 10, math.nan, True)), "feed"),
    (_job(Segment(10, 10, 10, 10, 1)), "saw_on"),
    (_job(), "no segments"),
    (MotionJob(1, ()), "no curves"),
    (_job(OK, curve="G6"), "unknown curve"),
    (MotionJob(1, (CurveJob("G1", (OK,)), CurveJob("G1", (OK,)))), "twice"),
    (_job(OK, job_id=0), "job_id"),
    (_job(OK, job_id=True), "job_id"),
    (_job(OK), "exactly G1..G5"),
    (MotionJob(1, tuple(CurveJob(n, (OK,)) for n in ("G1", "G2", "G3", "G4"))), "exactly G1..G5"),
    (MotionJob(1, tuple(CurveJob(n, (OK,)) for n in ("G2", "G1", "G3", "G4", "G5"))), "G2 where G1 is due"),
    (MotionJob(1, tuple(CurveJob(n, (OK,)) for n in ("G1", "G2", "G3", "G5", "G4"))), "G5 where G4 is due"),
])
def test_bad_jobs_are_rejected_with_a_reason(job, words):
    with pytest.raises(McuError) as err:
        validate_job(job, A)
    assert err.value.code == "job_rejected"
    assert words in err.value.message


def test_job_messages_structure_and_units():
    job = five_curves(job_from_curves(7, {"G1": [(100, 200, 50), (110, 200, 50)], "G2": [(300, 300, 40)]}))
    validate_job(job, A)
    msgs = job_messages(job, A)
    assert [m.TYPE for m in msgs] == (["JOB"] + ["CRV"] + ["SEG"] * 5 + ["CEND"]
                                      + ["CRV"] + ["SEG"] * 4 + ["CEND"]
                                      + ["CRV", "SEG", "CEND"] * 3 + ["JEND"])
    assert msgs[0] == c.JobBegin(7, 5)
    first_cut = msgs[3]                                  # the plunge to the first point
    assert (first_cut.x, first_cut.y, first_cut.z) == (A.x.counts(100), A.y.counts(200), A.z.counts(35))
    assert first_cut.saw_on and not msgs[2].saw_on
    assert first_cut.feed_um_s == 20000
    for m in msgs:
        c.encode(1, m)                                   # every one fits a frame


def test_a_curve_of_more_segments_than_the_mcu_takes_is_rejected():
    from firmware_protocol.job import MAX_SEGMENTS_PER_CURVE

    seg = Segment(100.0, 100.0, 50.0, 100.0, False)
    curves = [CurveJob(g, (seg,) * (MAX_SEGMENTS_PER_CURVE + 1 if g == "G2" else 2))
              for g in ("G1", "G2", "G3", "G4", "G5")]
    with pytest.raises(McuError) as e:
        validate_job(MotionJob(1, tuple(curves)), A)
    assert e.value.code == "job_rejected" and "G2" in e.value.message and "segments" in e.value.message
