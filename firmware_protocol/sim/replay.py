"""A job through the simulated MCU's core in-process, no serial line: its machine time alone.

``run_job`` opens a session on a ``McuCore`` (time scale 1, so its clock is
simulated seconds), feeds the job's frames in order whenever the core has a
free slot (a host that is never late), ticks it in ``dt_s`` steps and returns
one record per executed segment with the simulated time it ended at. Benches
compare this with the cell, where the 115200 baud line feeds the queue.
``rest_to_rest_s`` is the planner this one replaced: every segment from rest
to rest, for comparison.
"""

from __future__ import annotations

from .. import codec as c
from ..axes import Axes
from ..job import MotionJob, job_messages
from .core import McuCore
from .motion import Line, chain_time_s


def run_job(core: McuCore, job: MotionJob, *, dt_s: float = 0.002, limit_s: float = 3600.0) -> list[dict]:
    """Run ``job`` on ``core`` (cleared, at rest); records carry ``t_s`` from the job's start."""
    if core.cfg.time_scale != 1.0:
        raise ValueError("run_job needs a core with time_scale 1 (its clock is simulated time)")
    t0 = now = core.last_now
    log: list[dict] = []
    user = core.exec_log
    core.exec_log = lambda r: log.append(r | {"t_s": core.last_now - t0})
    try:
        for msg in (c.Hello(1, 1), c.Clear()):
            core.on_line(c.encode(0, msg)[:-1], now)
        pending, seq = list(job_messages(job, core.axes)), 1
        while now - t0 < limit_s:
            while pending and core.free > 0:
                core.on_line(c.encode(seq, pending.pop(0))[:-1], now)
                seq += 1
            core.on_line(c.encode(0, c.Heartbeat())[:-1], now)
            now += dt_s
            core.tick(now)
            core.take_output()
            if core.done or core.state == "fault":
                break
    finally:
        core.exec_log = user
    if not core.done:
        raise RuntimeError(f"job {job.job_id} did not finish: state {core.state}, fault {core.fault}")
    return log


def rest_to_rest_s(job: MotionJob, axes: Axes, start_mm, saw_spinup_s: float) -> float:
    """Machine time with every segment planned from rest to rest (the earlier simulator)."""
    total, pos, saw = 0.0, tuple(start_mm), False
    for curve in job.curves:
        for s in curve.segments:
            target = axes.to_mm(axes.to_counts((s.x_mm, s.y_mm, s.z_mm)))
            total += chain_time_s([Line.between(pos, target, s.feed_mm_s, axes)])
            total += saw_spinup_s if s.saw_on and not saw else 0.0
            pos, saw = target, s.saw_on
    return total
