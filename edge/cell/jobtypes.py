"""The motion job the cell hands to the MCU link (firmware_protocol.job).

Re-exported from firmware_protocol when it is installed; until then (and only
then) the dataclasses of the contract between issue 3 and issue 6, field for
field, so the motion planner can be built and tested on its own.
"""

from __future__ import annotations

try:
    from firmware_protocol.job import CurveJob, MotionJob, Segment  # noqa: F401
    FROM_PROTOCOL = True
except ImportError:  # pragma: no cover - only before firmware_protocol landed
    from dataclasses import dataclass

    FROM_PROTOCOL = False

    @dataclass(frozen=True)
    class Segment:
        x_mm: float
        y_mm: float
        z_mm: float
        feed_mm_s: float
        saw_on: bool

    @dataclass(frozen=True)
    class CurveJob:
        curve: str
        segments: tuple[Segment, ...]

    @dataclass(frozen=True)
    class MotionJob:
        job_id: int
        curves: tuple[CurveJob, ...]


def job_to_json(job: MotionJob) -> dict:
    return {"job_id": job.job_id, "curves": [
        {"curve": c.curve, "segments": [[s.x_mm, s.y_mm, s.z_mm, s.feed_mm_s, s.saw_on] for s in c.segments]}
        for c in job.curves]}


def segment_count(job: MotionJob) -> int:
    return sum(len(c.segments) for c in job.curves)
