"""Three Cartesian axes with finite speed and acceleration (the simulated plant).

A move is a straight line with a trapezoidal speed profile, from rest to rest.
Path speed and acceleration are the feed and the axis limits projected on the
line, so no axis exceeds its own limit. Times are simulated seconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..axes import Axes

Vec = tuple[float, float, float]


@dataclass
class Move:
    start: Vec
    end: Vec
    length: float
    unit: Vec
    v: float           # cruise speed, mm/s
    a: float           # path acceleration, mm/s^2
    t_acc: float
    duration: float

    @classmethod
    def plan(cls, start: Vec, end: Vec, feed_mm_s: float, axes: Axes) -> "Move":
        d = [e - s for s, e in zip(start, end)]
        length = math.sqrt(sum(x * x for x in d))
        if length < 1e-9:
            return cls(start, end, 0.0, (0.0, 0.0, 0.0), 0.0, 1.0, 0.0, 0.0)
        unit = tuple(x / length for x in d)
        v, a = feed_mm_s, math.inf
        for axis, u in zip(axes, unit):
            if abs(u) > 1e-12:
                v = min(v, axis.max_speed_mm_s / abs(u))
                a = min(a, axis.max_accel_mm_s2 / abs(u))
        if v * v / a > length:           # triangle profile: never reaches cruise
            v = math.sqrt(length * a)
        t_acc = v / a
        duration = 2 * t_acc + (length - v * t_acc) / v
        return cls(start, end, length, unit, v, a, t_acc, duration)

    def distance(self, t: float) -> float:
        if t <= 0:
            return 0.0
        if t >= self.duration:
            return self.length
        if t < self.t_acc:
            return 0.5 * self.a * t * t
        t_dec = self.duration - self.t_acc
        if t <= t_dec:
            return 0.5 * self.a * self.t_acc ** 2 + self.v * (t - self.t_acc)
        r = self.duration - t
        return self.length - 0.5 * self.a * r * r

    def speed(self, t: float) -> float:
        if t <= 0 or t >= self.duration:
            return 0.0
        return min(self.v, self.a * t, self.a * (self.duration - t))

    def point(self, s: float) -> Vec:
        return tuple(p + u * s for p, u in zip(self.start, self.unit))


@dataclass
class Stopping:
    """Braking along a move at full deceleration; never past the move's end."""
    move: Move
    s0: float
    v0: float

    @property
    def duration(self) -> float:
        return self.v0 / self.move.a if self.v0 > 0 else 0.0

    def distance(self, t: float) -> float:
        t = min(max(t, 0.0), self.duration)
        return min(self.move.length, self.s0 + self.v0 * t - 0.5 * self.move.a * t * t)
