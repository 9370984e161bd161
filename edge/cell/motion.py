"""The motion planner, pure: a plan's curves (base-frame mm) become the MCU's job.

Per curve, in cutting order G1..G5:

1. the curve's ground track (x, y) is resampled at ``spacing_mm`` along its
   length (both ends kept);
2. it is smoothed by a moving average, but no point moves further than
   ``smooth_tolerance_mm`` from the resampled (planned) curve, and the ends
   do not move at all;
3. the saw cuts at a height measured from the table plane, not from the
   carcass surface: ``table_z_mm + cut_height_mm``, never below
   ``table_z_mm + table_clearance_mm`` (the saw goes through the carcass and
   must not touch the table);
4. between curves the gantry travels at ``safe_z_mm`` with the saw off; it
   comes straight down fast to ``plunge_clearance_mm`` above the curve's
   highest point, plunges with the saw on at the plunge feed, and retracts
   up through its own kerf at the retract feed, then rises fast, saw off; the
   highest carcass point must stay ``surface_margin_mm`` below the safe height.

After the last curve the gantry parks, saw off, at the safe height. The whole
job is then checked (soft limits of the config and of the MCU, feed limits,
finite numbers, the table clearance, saw-off travel only at the safe height)
before anything is sent; a failed check raises ``MotionError`` and the cycle
faults with its reason.

Fault codes: ``motion_curve_missing``, ``motion_curve_too_short``,
``motion_not_finite``, ``motion_safe_height``, ``motion_soft_limit``,
``motion_feed_limit``, ``motion_below_table``, ``motion_unsafe_travel``,
``motion_too_many_segments``, ``motion_carcass_below_table`` (the plan puts the carcass under the table:
a wrong hand-eye).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from edge.config import MotionSection
from edge.errors import EdgeError

from .jobtypes import CurveJob, MotionJob, Segment
from .names import CURVES
Z_EPS_MM = 1e-6
BELOW_TABLE_TOLERANCE_MM = 10.0  # depth noise and a table plane a little off; a wrong frame is centimetres
Limits = tuple[tuple[float, float], tuple[float, float], tuple[float, float]]


class MotionError(EdgeError):
    """The job would be unsafe or impossible: it is never sent."""


def resample(xy: np.ndarray, spacing_mm: float) -> np.ndarray:
    """Points every ``spacing_mm`` along the polyline, both ends included."""
    step = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(step)])
    length = s[-1]
    n = max(1, int(np.ceil(length / spacing_mm - 1e-9)))
    t = np.linspace(0.0, length, n + 1)  # equal steps, each <= spacing_mm
    return np.column_stack([np.interp(t, s, xy[:, 0]), np.interp(t, s, xy[:, 1])])


def smooth_within(xy: np.ndarray, window: int, tolerance_mm: float) -> np.ndarray:
    """Moving average, each point pulled back to within ``tolerance_mm`` of its original."""
    if window <= 1 or len(xy) < 3:
        return xy.copy()
    half = window // 2
    padded = np.pad(xy, ((half, half), (0, 0)), mode="edge")
    kernel = np.ones(window) / window
    avg = np.column_stack([np.convolve(padded[:, k], kernel, mode="valid") for k in range(2)])
    delta = avg - xy
    dist = np.linalg.norm(delta, axis=1)
    scale = np.where(dist > tolerance_mm, tolerance_mm / np.maximum(dist, 1e-12), 1.0)
    out = xy + delta * scale[:, None]
    out[0], out[-1] = xy[0], xy[-1]
    return out


def _clear_of(top_mm: float, m: MotionSection, what: str) -> None:
    """The safe height clears ``top_mm`` by the surface margin, or motion_safe_height."""
    if top_mm + m.surface_margin_mm > m.safe_z_mm:
        raise MotionError("motion_safe_height", f"{what} at z={top_mm:.1f} mm is within "
                          f"{m.surface_margin_mm} mm of the safe height {m.safe_z_mm} mm")


def _curve_job(name: str, pts: np.ndarray, m: MotionSection, limits: Limits) -> CurveJob:
    pts = np.asarray(pts, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise MotionError("motion_curve_missing", f"{name}: expected (N, 3) points in mm, got shape {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise MotionError("motion_not_finite", f"{name}: the plan has NaN or infinite coordinates")
    if len(pts) < 2:
        raise MotionError("motion_curve_too_short", f"{name}: {len(pts)} point(s); a curve needs two")
    low = float(pts[:, 2].min())
    if low < m.table_z_mm - BELOW_TABLE_TOLERANCE_MM:  # a carcass cannot lie under its table: the frame is wrong
        raise MotionError("motion_carcass_below_table", f"{name}: the carcass surface at z={low:.1f} mm, below the "
                          f"table at {m.table_z_mm} mm: is handeye.json this camera's (a flipped z passes the "
                          "safe-height check with a carcass far taller than it sees)?")
    # the plan's own points inside the axes before anything is built from them: a point a kilometre off
    # would make a curve of a billion steps (or an infinite length) before the job's checks could see it
    for axis, k, (lo, hi) in zip("xy", (0, 1), limits[:2]):
        v = pts[:, k]
        if v.min() < lo or v.max() > hi:
            bad = v.min() if v.min() < lo else v.max()
            raise MotionError("motion_soft_limit", f"{name}: the plan's {axis}={bad:.6g} mm outside [{lo}, {hi}] mm")
    xy = pts[:, :2]
    length = float(np.sum(np.linalg.norm(np.diff(xy, axis=0), axis=1))) if len(xy) > 1 else 0.0
    steps = length / m.spacing_mm
    if steps > m.max_segments:
        raise MotionError("motion_too_many_segments", f"{name}: {length:.0f} mm long, {steps:.0f} steps of "
                          f"{m.spacing_mm} mm, more than {m.max_segments} segments")
    if length < m.spacing_mm:
        raise MotionError("motion_curve_too_short", f"{name}: {length:.2f} mm long, shorter than one step ({m.spacing_mm} mm)")
    top = float(pts[:, 2].max())
    _clear_of(top, m, f"{name}: carcass surface")
    track = smooth_within(resample(xy, m.spacing_mm), m.smooth_window, m.smooth_tolerance_mm)
    cut_z = m.table_z_mm + m.cut_height_mm
    above_z = min(m.safe_z_mm, max(cut_z, top + m.plunge_clearance_mm))  # rapid down to just above the meat
    (x0, y0), (xn, yn) = (float(v) for v in track[0]), (float(v) for v in track[-1])
    segs = [Segment(x0, y0, m.safe_z_mm, m.rapid_feed_mm_s, False),    # approach at the safe height
            Segment(x0, y0, above_z, m.rapid_feed_mm_s, False),        # straight down, clear of the carcass
            Segment(x0, y0, cut_z, m.plunge_feed_mm_s, True)]          # plunge, saw on
    segs += [Segment(float(x), float(y), cut_z, m.cut_feed_mm_s, True) for x, y in track[1:]]
    segs += [Segment(xn, yn, above_z, m.retract_feed_mm_s, True),      # retract out of the meat
             Segment(xn, yn, m.safe_z_mm, m.rapid_feed_mm_s, False)]   # and up, saw off
    return CurveJob(name, tuple(segs))


def plan_motion(curves_mm: Mapping[str, np.ndarray], m: MotionSection, job_id: int,
                mcu_limits: Limits | None = None, start_mm: tuple[float, float, float] | None = None,
                surface_top_mm: float | None = None) -> MotionJob:
    """The checked job for one cycle; raises MotionError with the reason. ``surface_top_mm``: the carcass's
    highest point (Plan.surface_top_mm), which the saw-off travels at the safe height pass over."""
    missing = [c for c in CURVES if c not in curves_mm]
    if missing:
        raise MotionError("motion_curve_missing", f"the plan lacks {', '.join(missing)}")
    if surface_top_mm is not None:
        _clear_of(surface_top_mm, m, "the carcass's highest point")
    limits = _limits(m, mcu_limits)
    jobs = [_curve_job(name, curves_mm[name], m, limits) for name in CURVES]
    first = list(jobs[0].segments)
    if start_mm is not None:  # rise straight up first, wherever the gantry is
        first.insert(0, Segment(float(start_mm[0]), float(start_mm[1]), m.safe_z_mm, m.plunge_feed_mm_s, False))
    jobs[0] = CurveJob(jobs[0].curve, tuple(first))
    last = jobs[-1]
    park = Segment(m.park_x_mm, m.park_y_mm, m.safe_z_mm, m.rapid_feed_mm_s, False)
    jobs[-1] = CurveJob(last.curve, last.segments + (park,))
    job = MotionJob(job_id, tuple(jobs))
    check_job(job, m, mcu_limits, start_mm)
    return job


def planned_duration_s(job: MotionJob, axis_speeds_mm_s: tuple[float, float, float] | None = None) -> float:
    """Each segment's length at its feed, from the first segment's end: the job's time without
    accelerations or spin-up (the cut's deadline adds its own factor and margin for those). With
    ``axis_speeds_mm_s`` (x, y, z: the link's), a segment is no faster than its slowest axis lets it be:
    a rapid straight down at 250 mm/s on a 100 mm/s z takes 2.5 times its feed's time."""
    pts = np.array([(s.x_mm, s.y_mm, s.z_mm) for c in job.curves for s in c.segments], dtype=np.float64)
    feeds = np.array([s.feed_mm_s for c in job.curves for s in c.segments], dtype=np.float64)
    if len(pts) < 2:
        return 0.0
    d = np.diff(pts, axis=0)
    length = np.linalg.norm(d, axis=1)
    speed = feeds[1:]
    if axis_speeds_mm_s is not None:
        share = np.abs(d) / np.maximum(length, 1e-12)[:, None]  # each axis's part of the direction
        with np.errstate(divide="ignore"):
            caps = np.where(share > 0, np.asarray(axis_speeds_mm_s, dtype=np.float64) / share, np.inf)
        speed = np.minimum(speed, caps.min(axis=1))
    return float(np.sum(length / speed))


def _limits(m: MotionSection, mcu: Limits | None) -> Limits:
    own = ((m.x_min_mm, m.x_max_mm), (m.y_min_mm, m.y_max_mm), (m.z_min_mm, m.z_max_mm))
    if mcu is None:
        return own
    return tuple((max(a[0], b[0]), min(a[1], b[1])) for a, b in zip(own, mcu))  # type: ignore[return-value]


def check_job(job: MotionJob, m: MotionSection, mcu_limits: Limits | None = None,
              start_mm: tuple[float, float, float] | None = None) -> None:
    """Every check the job must pass before it is sent; raises MotionError naming the first failure."""
    limits = _limits(m, mcu_limits)
    floor = m.table_z_mm + m.table_clearance_mm
    count = sum(len(c.segments) for c in job.curves)
    if count > m.max_segments:
        raise MotionError("motion_too_many_segments", f"{count} segments, more than {m.max_segments}")
    if not job.curves:
        raise MotionError("motion_curve_missing", "the job has no curves")
    prev = start_mm
    for c in job.curves:
        if len(c.segments) < 3:
            raise MotionError("motion_curve_too_short", f"{c.curve}: only {len(c.segments)} segments")
        for i, s in enumerate(c.segments):
            where = f"{c.curve} segment {i}"
            p = (s.x_mm, s.y_mm, s.z_mm)
            if not all(np.isfinite(v) for v in (*p, s.feed_mm_s)):
                raise MotionError("motion_not_finite", f"{where}: NaN or infinite value")
            for axis, v, (lo, hi) in zip("xyz", p, limits):
                if not lo <= v <= hi:
                    raise MotionError("motion_soft_limit", f"{where}: {axis}={v:.2f} mm outside [{lo}, {hi}] mm")
            if not 0.0 < s.feed_mm_s <= m.max_feed_mm_s:
                raise MotionError("motion_feed_limit", f"{where}: feed {s.feed_mm_s} mm/s outside (0, {m.max_feed_mm_s}]")
            if s.saw_on and s.feed_mm_s > m.max_cut_feed_mm_s:
                raise MotionError("motion_feed_limit", f"{where}: feed {s.feed_mm_s} mm/s with the saw on exceeds {m.max_cut_feed_mm_s}")
            if s.z_mm < floor - Z_EPS_MM:
                raise MotionError("motion_below_table", f"{where}: z={s.z_mm:.2f} mm below table + clearance {floor:.2f} mm")
            if prev is not None and not s.saw_on:
                moves_xy = abs(p[0] - prev[0]) > 1e-6 or abs(p[1] - prev[1]) > 1e-6
                low = min(p[2], prev[2]) < m.safe_z_mm - Z_EPS_MM
                if moves_xy and low:
                    raise MotionError("motion_unsafe_travel", f"{where}: travels with the saw off below the safe height")
            prev = p
