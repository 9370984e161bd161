"""The motion job the cell hands to the MCU link: firmware_protocol.job's dataclasses, plus JSON for the journal."""

from __future__ import annotations

from firmware_protocol.job import CurveJob, MotionJob, Segment

__all__ = ["CurveJob", "MotionJob", "Segment", "job_to_json", "segment_count"]


def job_to_json(job: MotionJob) -> dict:
    return {"job_id": job.job_id, "curves": [
        {"curve": c.curve, "segments": [[s.x_mm, s.y_mm, s.z_mm, s.feed_mm_s, s.saw_on] for s in c.segments]}
        for c in job.curves]}


def segment_count(job: MotionJob) -> int:
    return sum(len(c.segments) for c in job.curves)
