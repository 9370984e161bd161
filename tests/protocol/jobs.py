"""Jobs for tests about fewer curves: the MCU takes only jobs of G1..G5, in order, each once.

``five_curves`` completes a job (or a job's wire messages) with the curves it lacks, each one
segment that stays where the last one ended, saw off; ``curve_of`` picks one curve's records
out of an execution log.
"""

from __future__ import annotations

import dataclasses

from firmware_protocol import codec as c
from firmware_protocol.job import CURVE_NAMES, CurveJob, MotionJob, Segment


def five_curves(job):
    """A MotionJob, or a JOB..JEND message list, completed to G1..G5."""
    if isinstance(job, MotionJob):
        last = job.curves[-1].segments[-1]
        rest = tuple(CurveJob(name, (Segment(last.x_mm, last.y_mm, last.z_mm, last.feed_mm_s, False),))
                     for name in CURVE_NAMES[len(job.curves):])
        return MotionJob(job.job_id, job.curves + rest)
    msgs = list(job)
    begin, end = msgs[0], msgs[-1]
    assert isinstance(begin, c.JobBegin) and isinstance(end, c.JobEnd)
    last = [m for m in msgs if isinstance(m, c.Seg)][-1]
    rest = []
    for name in CURVE_NAMES[begin.n_curves:]:
        rest += [c.CurveBegin(name, 1), dataclasses.replace(last, curve=name, index=0, saw_on=False),
                 c.CurveEnd(name)]
    return [c.JobBegin(begin.job_id, len(CURVE_NAMES))] + msgs[1:-1] + rest + [end]


def curve_of(log, curve="G1"):
    return [r for r in log if r["curve"] == curve]
