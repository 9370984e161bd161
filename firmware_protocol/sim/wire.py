"""The serial line between host and MCU: byte-time pacing and fault injection.

A pty moves bytes as fast as the processes run, so the simulator models the
UART itself: each direction is a ``Wire`` that delivers a byte no earlier than
10 bit times (8N1) after the previous one, plus an optional fixed latency.
``Noise`` is the injected trouble: byte corruption, frame drops, duplicates.
"""

from __future__ import annotations

import collections
import random
from dataclasses import dataclass


class Wire:
    def __init__(self, baud: int, latency_s: float = 0.0):
        self.byte_s = 10.0 / baud if baud > 0 else 0.0
        self.latency_s = latency_s
        self._chunks: collections.deque = collections.deque()   # [t_first_done, bytes]
        self._free_t = 0.0          # when the line has finished the last queued byte

    def push(self, data: bytes, now: float) -> None:
        if not data:
            return
        start = max(now + self.latency_s, self._free_t)
        self._chunks.append([start + self.byte_s, bytes(data)])
        self._free_t = start + self.byte_s * len(data)

    def pop_ready(self, now: float) -> bytes:
        out = bytearray()
        while self._chunks:
            t_first, data = self._chunks[0]
            if now < t_first:
                break
            n = len(data) if self.byte_s == 0 else min(len(data), int((now - t_first) / self.byte_s) + 1)
            out += data[:n]
            if n == len(data):
                self._chunks.popleft()
            else:
                self._chunks[0] = [t_first + n * self.byte_s, data[n:]]
                break
        return bytes(out)

    def next_t(self) -> float | None:
        return self._chunks[0][0] if self._chunks else None

    def clear(self) -> None:
        self._chunks.clear()

    def busy_until(self) -> float:
        return self._free_t


@dataclass
class Noise:
    corrupt: float = 0.0        # probability per byte of being replaced by another byte
    drop: float = 0.0           # probability per frame of being lost whole
    duplicate: float = 0.0      # probability per frame of arriving twice
    seed: int | None = None

    def __post_init__(self):
        for name in ("corrupt", "drop", "duplicate"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be a probability, got {getattr(self, name)}")
        self.rng = random.Random(self.seed)
        self.counts = collections.Counter()

    def corrupt_bytes(self, data: bytes) -> bytes:
        if self.corrupt <= 0 or not data:
            return data
        out = bytearray(data)
        for i in range(len(out)):
            if self.rng.random() < self.corrupt:
                out[i] = (out[i] + self.rng.randrange(1, 256)) % 256
                self.counts["corrupted_bytes"] += 1
        return bytes(out)

    def frames(self, frame: bytes) -> list[bytes]:
        """What the line makes of one frame: [] (dropped), [f] or [f, f]."""
        if self.drop > 0 and self.rng.random() < self.drop:
            self.counts["dropped_frames"] += 1
            return []
        if self.duplicate > 0 and self.rng.random() < self.duplicate:
            self.counts["duplicated_frames"] += 1
            return [frame, frame]
        return [frame]
