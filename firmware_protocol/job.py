"""The motion job the cell hands to the link, in robot base-frame millimetres.

Data model per the contract with the cell. ``validate_job`` is the
host-side check before anything is sent; ``job_messages`` turns a job into the
sequenced wire messages (axis counts via ``axes``); ``job_from_curves`` is a
plain builder (approach, plunge, cut, retract) for tools and tests.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, Sequence

from .axes import Axes
from .codec import INT_MAX, CurveBegin, CurveEnd, JobBegin, JobEnd, Message, Seg
from .errors import McuError

CURVE_NAMES = ("G1", "G2", "G3", "G4", "G5")
MAX_SEGMENTS_PER_CURVE = 100_000


@dataclass(frozen=True)
class Segment:
    """One straight move to (x, y, z)."""
    x_mm: float
    y_mm: float
    z_mm: float
    feed_mm_s: float
    saw_on: bool


@dataclass(frozen=True)
class CurveJob:
    curve: str                        # "G1".."G5"
    segments: tuple[Segment, ...]     # approach, plunge, cut, retract as the planner built them


@dataclass(frozen=True)
class MotionJob:
    job_id: int                       # unique per cycle (the journal's cycle id)
    curves: tuple[CurveJob, ...]

    @property
    def n_segments(self) -> int:
        return sum(len(c.segments) for c in self.curves)


def _reject(reason: str) -> McuError:
    return McuError("job_rejected", reason)


def validate_job(job: MotionJob, axes: Axes) -> None:
    """Raise McuError('job_rejected', why) unless every segment is safe to send."""
    if not isinstance(job, MotionJob):
        raise _reject(f"not a MotionJob: {type(job).__name__}")
    if isinstance(job.job_id, bool) or not isinstance(job.job_id, int) or not 1 <= job.job_id <= INT_MAX:
        raise _reject(f"job_id must be an integer 1..{INT_MAX}, got {job.job_id!r}")
    if not job.curves:
        raise _reject("job has no curves")
    seen: set[str] = set()
    for k, curve in enumerate(job.curves):
        if curve.curve not in CURVE_NAMES:
            raise _reject(f"unknown curve {curve.curve!r} (expected one of {', '.join(CURVE_NAMES)})")
        if curve.curve in seen:
            raise _reject(f"curve {curve.curve} appears twice")
        seen.add(curve.curve)
        if curve.curve != CURVE_NAMES[k]:         # k < 5: the names are known and distinct
            raise _reject(f"curve {curve.curve} where {CURVE_NAMES[k]} is due: the MCU takes "
                          "G1..G5 in cutting order")
        if not curve.segments:
            raise _reject(f"curve {curve.curve} has no segments")
        if len(curve.segments) > MAX_SEGMENTS_PER_CURVE:
            raise _reject(f"curve {curve.curve} has {len(curve.segments)} segments")
        for i, seg in enumerate(curve.segments):
            _check_segment(f"{curve.curve} segment {i}", seg, axes)
    if len(job.curves) != len(CURVE_NAMES):
        raise _reject(f"job has {len(job.curves)} curves; the MCU takes exactly G1..G5")


def _check_segment(where: str, seg: Segment, axes: Axes) -> None:
    if not isinstance(seg, Segment):
        raise _reject(f"{where}: not a Segment")
    for axis, value in zip(axes, (seg.x_mm, seg.y_mm, seg.z_mm)):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise _reject(f"{where}: {axis.name} = {value!r} is not a finite number")
        try:
            counts = axis.counts(value)
        except OverflowError:  # a finite mm no count holds (1e308)
            counts = None
        if counts is None or not axis.min_counts <= counts <= axis.max_counts:
            raise _reject(f"{where}: {axis.name} = {value:.3f} mm outside soft limits "
                          f"[{axis.min_mm:.3f}, {axis.max_mm:.3f}] mm")
    feed = seg.feed_mm_s
    if isinstance(feed, bool) or not isinstance(feed, (int, float)) or not math.isfinite(feed):
        raise _reject(f"{where}: feed {feed!r} is not a finite number")
    if not 0.001 <= feed <= axes.max_feed_mm_s:
        raise _reject(f"{where}: feed {feed} mm/s outside (0, {axes.max_feed_mm_s}] mm/s")
    if not isinstance(seg.saw_on, bool):
        raise _reject(f"{where}: saw_on must be a bool, got {seg.saw_on!r}")


def job_messages(job: MotionJob, axes: Axes) -> list[Message]:
    """The sequenced wire messages of a (validated) job, in order."""
    out: list[Message] = [JobBegin(job.job_id, len(job.curves))]
    for curve in job.curves:
        out.append(CurveBegin(curve.curve, len(curve.segments)))
        for i, s in enumerate(curve.segments):
            x, y, z = axes.to_counts((s.x_mm, s.y_mm, s.z_mm))
            out.append(Seg(curve.curve, i, x, y, z, max(1, round(s.feed_mm_s * 1000)), s.saw_on))
        out.append(CurveEnd(curve.curve))
    out.append(JobEnd(job.job_id))
    return out


def job_from_curves(job_id: int, curves_mm: Mapping[str, Sequence[Sequence[float]]], *,
                    clearance_mm: float = 40.0, plunge_mm: float = 15.0,
                    cut_feed_mm_s: float = 40.0, travel_feed_mm_s: float = 150.0,
                    plunge_feed_mm_s: float = 20.0) -> MotionJob:
    """Approach above the first point (saw off), plunge to ``plunge_mm`` below the
    curve (saw on), follow the curve at that depth, retract (saw on, then off)."""
    curves = []
    for name, points in curves_mm.items():
        pts = [tuple(float(v) for v in p) for p in points]
        if not pts:
            raise _reject(f"curve {name} has no points")
        top = max(p[2] for p in pts) + clearance_mm
        x0, y0, z0 = pts[0]
        xe, ye, _ = pts[-1]
        segs = [Segment(x0, y0, top, travel_feed_mm_s, False),
                Segment(x0, y0, z0 - plunge_mm, plunge_feed_mm_s, True)]
        segs += [Segment(x, y, z - plunge_mm, cut_feed_mm_s, True) for x, y, z in pts[1:]]
        segs += [Segment(xe, ye, top, plunge_feed_mm_s, True),
                 Segment(xe, ye, top, travel_feed_mm_s, False)]
        curves.append(CurveJob(name, tuple(segs)))
    return MotionJob(job_id, tuple(curves))
