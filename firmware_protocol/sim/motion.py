"""Three Cartesian axes with finite speed and acceleration (the simulated plant).

A move is a straight line (``Line``). Its path speed limit and path
acceleration are the feed and the axis limits projected on the line, so no
axis exceeds its own limit. Consecutive moves are planned together, as GRBL,
Marlin and Klipper do (``plan_chain``):

- the speed at a junction is limited by the angle between the two moves
  (GRBL's junction deviation: the speed at which a circle that stays within
  ``deviation_mm`` of the corner could be taken at the junction's
  acceleration) and by both moves' speed limits;
- a backward pass from rest at the end of the last known move, so the machine
  can always stop within the moves it knows;
- a forward pass from the current speed, never accelerating faster than a
  move's acceleration allows.

Each move then runs a trapezoidal profile (``Profile``) from its entry to its
exit speed. Braking (STOP, a fault) decelerates at full rate along the
planned path (``brake_pieces``): the backward pass guarantees it comes to rest
within the known moves and never exceeds a junction's limit. Times are
simulated seconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

from ..axes import Axes

Vec = tuple[float, float, float]

# GRBL's default ($11); at 2000 mm/s^2 a 90 degree corner is taken at ~7 mm/s.
JUNCTION_DEVIATION_MM = 0.01


@dataclass(frozen=True)
class Line:
    start: Vec
    end: Vec
    length: float
    unit: Vec
    v_max: float         # feed, capped by every axis's speed limit, mm/s
    a: float             # path acceleration, mm/s^2

    @classmethod
    def between(cls, start: Vec, end: Vec, feed_mm_s: float, axes: Axes) -> "Line":
        d = [e - s for s, e in zip(start, end)]
        length = math.sqrt(sum(x * x for x in d))
        if length < 1e-9:
            return cls(tuple(start), tuple(end), 0.0, (0.0, 0.0, 0.0), 0.0, 1.0)
        unit = tuple(x / length for x in d)
        v, a = feed_mm_s, math.inf
        for axis, u in zip(axes, unit):
            if abs(u) > 1e-12:
                v = min(v, axis.max_speed_mm_s / abs(u))
                a = min(a, axis.max_accel_mm_s2 / abs(u))
        return cls(tuple(start), tuple(end), length, unit, v, a)

    def point(self, s: float) -> Vec:
        return tuple(p + u * s for p, u in zip(self.start, self.unit))

    def rest_from(self, p: Vec, s: float) -> "Line":
        """The part of this line from ``p`` (``s`` along it) to its end."""
        return Line(p, self.end, max(0.0, self.length - s), self.unit, self.v_max, self.a)


def junction_speed(prev: Line, nxt: Line, deviation_mm: float = JUNCTION_DEVIATION_MM) -> float:
    """Highest speed at the corner between ``prev`` and ``nxt`` (GRBL's junction deviation)."""
    if prev.length == 0.0 or nxt.length == 0.0:
        return 0.0                                  # no direction: stop there
    v_limit = min(prev.v_max, nxt.v_max)
    cos_theta = -sum(a * b for a, b in zip(prev.unit, nxt.unit))   # theta: the corner's inside angle
    if cos_theta < -0.999999:
        return v_limit                              # straight on
    if cos_theta > 0.999999:
        return 0.0                                  # full reversal
    sin_half = math.sqrt(0.5 * (1.0 - cos_theta))
    a = min(prev.a, nxt.a)
    return min(v_limit, math.sqrt(a * deviation_mm * sin_half / (1.0 - sin_half)))


def plan_chain(lines: Sequence[Line], v_entry: float,
               deviation_mm: float = JUNCTION_DEVIATION_MM) -> list[float]:
    """Exit speed of every line, entering the first at ``v_entry``, at rest after the last."""
    n = len(lines)
    if n == 0:
        return []
    exit_max = [junction_speed(lines[i], lines[i + 1], deviation_mm) for i in range(n - 1)] + [0.0]
    for i in range(n - 2, -1, -1):                  # backward: always able to stop in time
        nxt = lines[i + 1]
        exit_max[i] = min(exit_max[i], math.sqrt(exit_max[i + 1] ** 2 + 2 * nxt.a * nxt.length))
    exits, v = [], v_entry
    for line, cap in zip(lines, exit_max):          # forward: accelerate no faster than allowed
        v = min(cap, math.sqrt(v * v + 2 * line.a * line.length)) if line.length else min(cap, v)
        exits.append(v)
    return exits


@dataclass(frozen=True)
class Profile:
    """Trapezoidal speed along ``line``: accelerate from v0, cruise at vp, decelerate to v1."""
    line: Line
    v0: float
    v1: float
    vp: float
    t_acc: float
    t_cruise: float
    t_dec: float

    @classmethod
    def plan(cls, line: Line, v0: float, v1: float, v_max: float | None = None) -> "Profile":
        L, a = line.length, line.a
        if L == 0.0:
            return cls(line, v0, v0, v0, 0.0, 0.0, 0.0)
        # whatever the passes said, stay within what the line's acceleration allows; a
        # residual at rounding level (a brake that stops exactly at the end) is rest
        residual = v0 * v0 - 2 * a * L
        if residual <= 1e-12 * max(1.0, v0 * v0):
            residual = 0.0
        v1 = min(max(v1, math.sqrt(residual)), math.sqrt(v0 * v0 + 2 * a * L))
        cap = line.v_max if v_max is None else v_max
        vp = min(cap, math.sqrt(a * L + 0.5 * (v0 * v0 + v1 * v1)))
        vp = max(vp, v0, v1)
        d_acc = (vp * vp - v0 * v0) / (2 * a)
        d_dec = (vp * vp - v1 * v1) / (2 * a)
        d_cruise = max(0.0, L - d_acc - d_dec)
        t_cruise = d_cruise / vp if vp > 0 else 0.0
        return cls(line, v0, v1, vp, (vp - v0) / a, t_cruise, (vp - v1) / a)

    @property
    def duration(self) -> float:
        return self.t_acc + self.t_cruise + self.t_dec

    def distance(self, t: float) -> float:
        a, L = self.line.a, self.line.length
        if t <= 0:
            return 0.0
        if t >= self.duration:
            return L
        if t < self.t_acc:
            return self.v0 * t + 0.5 * a * t * t
        d_acc = self.v0 * self.t_acc + 0.5 * a * self.t_acc ** 2
        t -= self.t_acc
        if t < self.t_cruise:
            return d_acc + self.vp * t
        t -= self.t_cruise
        return min(L, d_acc + self.vp * self.t_cruise + self.vp * t - 0.5 * a * t * t)

    def speed(self, t: float) -> float:
        if t <= 0:
            return self.v0
        if t >= self.duration:
            return self.v1
        a = self.line.a
        if t < self.t_acc:
            return self.v0 + a * t
        if t < self.t_acc + self.t_cruise:
            return self.vp
        return max(0.0, self.vp - a * (t - self.t_acc - self.t_cruise))


def brake_pieces(lines: Sequence[Line], v0: float) -> list[tuple[Profile, bool]]:
    """Full deceleration from ``v0`` along ``lines``: (profile, reaches that line's end) per line used.

    The last piece ends at rest; if the lines run out first (which a plan from
    ``plan_chain`` never allows) the last one ends at its end point anyway.
    """
    out: list[tuple[Profile, bool]] = []
    v = v0
    for i, line in enumerate(lines):
        if v <= 0.0:
            break
        if line.length == 0.0:
            continue
        stop_s = v * v / (2 * line.a)
        if stop_s < line.length or i == len(lines) - 1:
            s = min(stop_s, line.length)
            short = Line(line.start, line.point(s), s, line.unit, line.v_max, line.a)
            out.append((Profile.plan(short, v, 0.0, v_max=v), s >= line.length))
            break
        v1 = math.sqrt(max(0.0, v * v - 2 * line.a * line.length))
        out.append((Profile.plan(line, v, v1, v_max=v), True))
        v = v1
    return out


def chain_time_s(lines: Sequence[Line], deviation_mm: float = JUNCTION_DEVIATION_MM) -> float:
    """Time for a fully known chain from rest to rest (tests and benches)."""
    exits = plan_chain(lines, 0.0, deviation_mm)
    entries = [0.0] + exits[:-1]
    return sum(Profile.plan(l, v0, v1).duration for l, v0, v1 in zip(lines, entries, exits))
