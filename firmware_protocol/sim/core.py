"""The MCU side of PROTOCOL.md as a pure state machine (no I/O; the caller gives ``now``).

``now`` is wall-clock seconds (watchdog, status period, NAK hold-off are wall
time, like the host's heartbeat); motion runs on simulated time, ``time_scale``
times faster. ``on_line`` takes one received line, ``tick`` advances time,
``take_output`` returns the encoded frames to transmit.

Motion (``motion.py``) is planned through junctions over the queued segments
(the look-ahead is the queue, ``buffer_slots`` deep): a segment's exit speed is
raised when the next ones arrive, and the last known segment always ends at
rest. A saw change, a curve or job marker and a zero-length segment are
junctions the machine stops at (the saw never starts or stops while moving).
"""

from __future__ import annotations

import collections
import random
from dataclasses import dataclass
from typing import Callable, Optional

from .. import codec as c
from ..axes import DEFAULT_AXES, Axes
from ..job import CURVE_NAMES
from .motion import JUNCTION_DEVIATION_MM, Line, Profile, brake_pieces, plan_chain

IDLE, RUNNING, STOPPED, FAULT = "idle", "running", "stopped", "fault"
# NAK reason of a bad line, by the codec's FrameError reason; anything else is noise ("crc")
NAK_REASON = {"length": "too_long", "range": "range"}


@dataclass
class SimConfig:
    axes: Axes = DEFAULT_AXES
    buffer_slots: int = 32
    watchdog_s: float = 1.0
    status_s: float = 0.1
    time_scale: float = 1.0
    saw_spinup_s: float = 0.3           # simulated seconds before moving with a fresh saw
    junction_deviation_mm: float = JUNCTION_DEVIATION_MM
    nak_holdoff_s: float = 0.0            # >0 rate-limits NAKs per expected value
    storm_lines: int = 16
    boot_id: Optional[str] = None
    # one-shot faults at a segment: K, the job's K-th (0-based), or a curve's name "Gk", the middle
    # segment of that curve in whichever job first runs it (its CB frame gives the count)
    reset_at_segment: Optional[int | str] = None   # reboot when the segment starts
    stall_at_segment: Optional[int | str] = None   # an axis stalls halfway through the segment
    idle_at_segment: Optional[int | str] = None    # drop the job and report idle when the segment starts
    mute_at_segment: Optional[int | str] = None    # transmit nothing for mute_s once the segment starts
    mute_s: float = 3.0
    home_mm: tuple[float, float, float] = (0.0, 0.0, 400.0)
    seed: Optional[int] = None


class McuCore:
    def __init__(self, config: SimConfig, now: float,
                 exec_log: Optional[Callable[[dict], None]] = None):
        self.cfg = config
        self.axes = config.axes
        self.rng = random.Random(config.seed)
        self.exec_log = exec_log or (lambda record: None)
        self.pos = tuple(config.home_mm)
        self.reboots = 0
        self._reset_armed = config.reset_at_segment is not None
        self._stall_armed = config.stall_at_segment is not None
        self._idle_armed = config.idle_at_segment is not None
        self._mute_armed = config.mute_at_segment is not None
        self._curve_segments: dict[str, int] = {}  # of the job running: its curves' segment counts
        self.mute_until = -1.0
        self._out: list[bytes] = []
        self._tx_seq = 0
        self._boot(now, config.boot_id)

    # ------------------------------------------------------------ state
    def _boot(self, now: float, boot_id: Optional[str] = None) -> None:
        self.boot_id = boot_id or "%08X" % self.rng.getrandbits(32)
        self.state, self.fault = FAULT, "reset"        # latched at every boot
        self.session = False
        self.expected = 1
        self.queue: collections.deque = collections.deque()
        self.ooo: dict[int, c.Message] = {}            # frames that overtook a lost one
        self.rx_job: Optional[dict] = None             # structure of the job being received
        self.job_ended = False  # the running job's JEND taken: nothing more of it may come (not after a STOP)
        self.job_id, self.executed, self.done = 0, 0, False
        self.seg: Optional[Line] = None                # the whole segment being executed
        self.move: Optional[Profile] = None            # its profile from where it was last planned
        self.speed = 0.0                               # path speed where the last move ended
        self.replan = False                            # segments arrived: raise the exit speed
        self.braking: collections.deque = collections.deque()   # (profile, seg_info, reaches end)
        self.seg_info: Optional[tuple[str, int, bool]] = None
        self.move_t = 0.0                              # simulated seconds into self.move
        self.stop_t = 0.0                              # simulated seconds into self.braking[0]
        self.dwell_left = 0.0
        self.saw_on = False
        self.stall_frozen = False
        self.last_host_t = now
        self.last_status_t = -1e9
        self.last_now = now
        self.bad_streak = 0
        self.nak_last = (None, -1e9)
        self.ack_pending = False
        self.reported_free = self.cfg.buffer_slots
        self.token = 0
        self._send(c.Boot(self.boot_id))
        self._status(now)

    @property
    def free(self) -> int:
        return self.cfg.buffer_slots - len(self.queue) - len(self.ooo)

    @property
    def at_rest(self) -> bool:
        return self.move is None and not self.braking

    def position_counts(self) -> tuple[int, int, int]:
        return self.axes.to_counts(self.pos)

    # ------------------------------------------------------------ output
    def _send(self, msg: c.Message) -> None:
        self._out.append(c.encode(self._tx_seq, msg))
        self._tx_seq = (self._tx_seq + 1) % (c.SEQ_RING + 1)

    def _status(self, now: float, token: int = 0) -> None:
        curve, seg = (self.seg_info[0], self.seg_info[1]) if self.seg_info else (None, None)
        x, y, z = self.position_counts()
        self._send(c.Status(self.state, self.boot_id, self.job_id, curve, seg, x, y, z,
                            self.saw_on, self.fault, self.expected, self.free, self.executed,
                            self.done, token))
        self.last_status_t = now
        self.reported_free = self.free

    def _ack(self) -> None:
        self._send(c.Ack(self.expected, self.free))
        self.reported_free = self.free
        self.ack_pending = False

    def _nak(self, now: float, reason: str) -> None:
        last_expected, last_t = self.nak_last
        if last_expected == self.expected and now - last_t < self.cfg.nak_holdoff_s:
            return
        self.nak_last = (self.expected, now)
        self._send(c.Nak(self.expected, self.free, reason))
        self.reported_free = self.free
        self.ack_pending = False

    def take_output(self) -> list[bytes]:
        out, self._out = self._out, []
        return [] if self.last_now < self.mute_until else out   # a dead transmitter: frames go nowhere

    # ------------------------------------------------------------ input
    def _bad_line(self, now: float, reason: str) -> None:
        self.bad_streak += 1
        if self.bad_streak == self.cfg.storm_lines:  # latched and announced once, not once per line after it
            self._latch(now, "checksum_storm", announce=self.session)
        if self.session:
            self._nak(now, reason)

    def on_lines(self, lines, now: float) -> None:
        """The lines read in one pass: each handled in order, and the ACKs they earn merged into one
        (PROTOCOL.md §6, §9), sent after them."""
        for line in lines:
            self._on_line(line, now)
        if self.ack_pending:
            self._ack()

    def on_line(self, line: bytes, now: float) -> None:
        """One line, alone in its pass."""
        self.on_lines((line,), now)

    def _on_line(self, line: bytes, now: float) -> None:
        if not line:
            return
        try:
            frame = c.decode(line)
        except c.FrameError as err:       # every bad line counts towards the storm
            self._bad_line(now, NAK_REASON.get(err.reason, "crc"))
            return
        if frame.msg.DIR != c.HOST:       # our own frames echoed back (a wiring fault): a bad line
            self._bad_line(now, "crc")    # too, "a type error" (PROTOCOL.md §2, §6)
            return
        self.bad_streak = 0
        self.last_host_t = now
        msg = frame.msg
        if not msg.SEQUENCED:
            self._out_of_band(msg, now)
        elif not self.session:
            if now - self.last_status_t >= self.cfg.nak_holdoff_s:
                self._status(now)         # tells a host that lost track of us who we are
        else:
            self._sequenced(frame.seq, msg, now)

    def _out_of_band(self, msg: c.Message, now: float) -> None:
        if isinstance(msg, c.Hello):
            if self.state == RUNNING:
                self._latch(now, "session")
            # any HELLO ends the session; only one of our version opens the next (INFO tells
            # the host which version we speak, so it can refuse us)
            self.session, self.expected = msg.version == c.PROTOCOL_VERSION, 1
            self.rx_job = None
            self.ooo.clear()
            self.nak_last = (None, -1e9)
            self._send(c.Info(c.PROTOCOL_VERSION, msg.nonce, self.cfg.buffer_slots,
                              round(self.cfg.watchdog_s * 1000), round(self.cfg.status_s * 1000),
                              self.boot_id, **self.axes.info_fields()))
        elif isinstance(msg, c.Stop):
            self._stop(now)
            self._status(now)
        elif isinstance(msg, c.Clear):
            # refused (answered by the unchanged status) while the axes still brake
            if self.at_rest and self.state in (FAULT, STOPPED):
                self.state, self.fault = IDLE, None
                self.queue.clear()
                self.rx_job = None
                self.job_id, self.executed, self.done = 0, 0, False
            self._status(now)
        elif isinstance(msg, c.Query):
            self.token = msg.token
            self._status(now, token=msg.token)
        elif isinstance(msg, c.Heartbeat) and self.session:
            # a short answer the host hears even while the queue is full and nothing else flows
            # (a lone STA of ~70 bytes is lost half the time on a 1 %-per-byte line)
            self.ack_pending = True

    def _sequenced(self, seq: int, msg: c.Message, now: float) -> None:
        ahead = c.seq_diff(seq, self.expected)
        if ahead == 0:
            self._take(msg, now)
            while self.expected in self.ooo:      # the gap is filled: take what overtook it
                self._take(self.ooo.pop(self.expected), now)
            if self.ooo:
                self._nak(now, "gap")             # the next hole, at once
        elif ahead < self.cfg.buffer_slots:
            if seq not in self.ooo:               # else a duplicate of one we hold
                if self.free <= 0:
                    return self._latch(now, "buffer_overflow")
                self.ooo[seq] = msg               # keep it (it has a slot) until the gap fills
            self._nak(now, "gap")
        elif ahead < c.SEQ_RING // 2:
            self._nak(now, "gap")                 # beyond any window the host may use
        else:
            self.ack_pending = True               # duplicate: its ACK was lost; re-ACK, never re-run

    def _take(self, msg: c.Message, now: float) -> None:
        """The next frame in sequence: check it and queue it (or discard it)."""
        self.expected = c.seq_add(self.expected, 1)
        self.ack_pending = True
        if self.state == FAULT:
            return                        # latched: taken off the line, never executed
        if isinstance(msg, c.JobBegin):
            if self.rx_job is not None or self.state == RUNNING or not self.at_rest:
                return self._latch(now, "protocol")
            if msg.job_id == 0 or msg.n_curves != len(CURVE_NAMES):   # 0 is STA's "no job"
                return self._latch(now, "protocol")
            self.rx_job = {"job_id": msg.job_id, "curves": 0, "curve": None, "next": 0, "n": 0}
            self.job_ended = False
            self.state, self.job_id, self.executed, self.done = RUNNING, msg.job_id, 0, False
            self.seg_info = None
            return self._enqueue(msg, now, state_changed=True)
        if self.rx_job is None:
            if self.job_ended and self.state == RUNNING:   # nothing more belongs to the job
                return self._latch(now, "protocol")
            return                        # frames of a stopped job still on the wire
        problem = self._check(msg)
        if problem:
            return self._latch(now, problem)
        self._enqueue(msg, now)

    def _check(self, msg: c.Message) -> Optional[str]:
        job = self.rx_job
        if isinstance(msg, c.CurveBegin):      # G1..G5, each once, in cutting order
            if (job["curve"] is not None or job["curves"] >= len(CURVE_NAMES)
                    or msg.curve != CURVE_NAMES[job["curves"]] or msg.n_segments == 0):
                return "protocol"
            job.update(curve=msg.curve, next=0, n=msg.n_segments, curves=job["curves"] + 1)
        elif isinstance(msg, c.Seg):
            if msg.curve != job["curve"] or msg.index != job["next"] or msg.index >= job["n"]:
                return "protocol"
            for axis, v in zip(self.axes, (msg.x, msg.y, msg.z)):
                if not axis.min_counts <= v <= axis.max_counts:
                    return "limit"
            if not 1 <= msg.feed_um_s <= round(self.axes.max_feed_mm_s * 1000):
                return "bad_segment"
            job["next"] += 1
        elif isinstance(msg, c.CurveEnd):
            if msg.curve != job["curve"] or job["next"] != job["n"]:
                return "protocol"
            job["curve"] = None
        elif isinstance(msg, c.JobEnd):
            if (msg.job_id != job["job_id"] or job["curve"] is not None
                    or job["curves"] != len(CURVE_NAMES)):
                return "protocol"
            self.rx_job, self.job_ended = None, True
        return None

    def _enqueue(self, msg: c.Message, now: float, state_changed: bool = False) -> None:
        if self.free <= 0:                # ooo frames hold their slots: popped before _take
            return self._latch(now, "buffer_overflow")
        self.queue.append(msg)
        if isinstance(msg, c.Seg) and self.move is not None:
            self.replan = True
        if state_changed:
            self._status(now)

    # ------------------------------------------------------------ faults and stop
    def _halt_motion(self, freeze: bool) -> None:
        """Saw off and queue dropped at once; the axes brake at full rate along the planned
        path (through queued segments if the braking needs them) or, ``freeze``, stop dead."""
        if self.move is not None and not freeze:
            s, v = self.move.distance(self.move_t), self.move.speed(self.move_t)
            ahead = self._chain_ahead(self.move.line.end, self.seg_info[2])
            lines = [self.move.line.rest_from(self.pos, s)] + [line for line, _ in ahead]
            infos = [self.seg_info] + [(m.curve, m.index, m.saw_on) for _, m in ahead]
            self.braking.extend((p, info, full) for (p, full), info
                                in zip(brake_pieces(lines, v), infos))
            self.stop_t = 0.0
        self.move, self.seg, self.speed, self.replan = None, None, 0.0, False
        if not self.braking:
            self.seg_info = None
        self.queue.clear()
        self.saw_on = False
        self.dwell_left = 0.0

    def _stop(self, now: float) -> None:
        if self.state != RUNNING:
            return
        self._halt_motion(freeze=False)
        self.rx_job, self.job_ended = None, False   # what of the job is still on the wire is discarded
        if self.at_rest:
            self.state = STOPPED

    def _latch(self, now: float, code: str, announce: bool = True) -> None:
        self._halt_motion(freeze=(code == "stall"))
        self.rx_job = None
        if self.state != FAULT:
            self.state, self.fault = FAULT, code
        if announce:
            self._status(now)

    # ------------------------------------------------------------ time
    def tick(self, now: float) -> None:
        dt = max(0.0, now - self.last_now) * self.cfg.time_scale
        self.last_now = now
        self._advance(dt, now)
        if self.session and self.state == RUNNING and now - self.last_host_t > self.cfg.watchdog_s:
            self._latch(now, "watchdog")
        if now - self.last_status_t >= self.cfg.status_s:
            self._status(now)
        elif self.reported_free < self.cfg.buffer_slots // 2 and self.free > self.reported_free:
            self._ack()                   # window update for a host waiting on slots
        if self.ack_pending:
            self._ack()

    def next_deadline(self, now: float) -> float:
        """Latest wall time by which ``tick`` must run again."""
        t = self.last_status_t + self.cfg.status_s
        if self.session and self.state == RUNNING:
            t = min(t, self.last_host_t + self.cfg.watchdog_s + 1e-3)
        if not self.at_rest or self.queue or self.dwell_left > 0:
            t = min(t, now + 0.005)
        return t

    def _advance(self, dt: float, now: float) -> None:
        while dt > 0:
            if self.braking:
                dt = self._advance_braking(dt, now)
                continue
            if self.dwell_left > 0:
                used = min(dt, self.dwell_left)
                self.dwell_left -= used
                dt -= used
                continue
            if self.move is not None:
                dt = self._advance_move(dt, now)
                continue
            if not self.queue or self.state != RUNNING:
                return
            self._execute(self.queue.popleft(), now)

    def _advance_braking(self, dt: float, now: float) -> float:
        piece, info, reaches_end = self.braking[0]
        self.seg_info = info
        used = min(dt, piece.duration - self.stop_t)
        self.stop_t += used
        self.pos = piece.line.point(piece.distance(self.stop_t))
        if self.stop_t >= piece.duration - 1e-12:
            self.braking.popleft()
            self.stop_t, self.pos = 0.0, piece.line.end
            if reaches_end:                   # braked through this segment's end: it ran, once
                self._log_executed(info)
            if not self.braking:
                self.seg_info = None
                if self.state == RUNNING:
                    self.state = STOPPED
                self._status(now)
        return dt - used

    def _chain_ahead(self, start, saw_on: bool) -> list[tuple[Line, c.Seg]]:
        """The queued segments the machine may run through without stopping, as lines."""
        out, p = [], start
        for msg in self.queue:
            if not isinstance(msg, c.Seg) or msg.saw_on != saw_on:
                break                         # a marker or a saw change: stop there
            line = Line.between(p, self.axes.to_mm((msg.x, msg.y, msg.z)), msg.feed_um_s / 1000.0,
                                self.axes)
            out.append((line, msg))
            if line.length == 0.0:
                break                         # no direction: stop there
            p = line.end
        return out

    def _plan_move(self, line: Line, v0: float) -> None:
        lines = [line] + [ln for ln, _ in self._chain_ahead(line.end, self.seg_info[2])]
        exits = plan_chain(lines, v0, self.cfg.junction_deviation_mm)
        self.move, self.move_t, self.replan = Profile.plan(line, v0, exits[0]), 0.0, False

    def _at(self, where: int | str | None, here) -> bool:
        """Whether the segment ``here`` ((curve, index) of the running job) is where a one-shot fault was
        asked for: the job's segment K, or the middle segment of curve ``where``."""
        if isinstance(where, str):
            return here is not None and here[0] == where and here[1] == self._curve_segments.get(where, 0) // 2
        return self.executed == where

    def _log_executed(self, info: tuple[str, int, bool]) -> None:
        self.executed += 1
        self.exec_log({"job_id": self.job_id, "curve": info[0], "segment": info[1],
                       "x_mm": round(self.pos[0], 4), "y_mm": round(self.pos[1], 4),
                       "z_mm": round(self.pos[2], 4), "saw_on": self.saw_on})

    def _advance_move(self, dt: float, now: float) -> float:
        if self.replan:                       # more segments known: plan on from here, this speed
            mv = self.move
            s = mv.distance(self.move_t)
            self._plan_move(mv.line.rest_from(self.pos, s), mv.speed(self.move_t))
        mv = self.move
        used = min(dt, mv.duration - self.move_t)
        if self._stall_armed and self._at(self.cfg.stall_at_segment, self.seg_info):
            left = mv.line.length - mv.distance(self.move_t + used)
            if left <= self.seg.length / 2:   # the axis stops following halfway through
                self.pos = self.seg.point(self.seg.length / 2)
                self._stall_armed = False
                self._latch(now, "stall")
                return 0.0
        self.move_t += used
        self.pos = mv.line.point(mv.distance(self.move_t))
        if self.move_t >= mv.duration - 1e-12:
            self.pos, self.move, self.speed = mv.line.end, None, mv.v1
            self._log_executed(self.seg_info)
        return dt - used

    def _execute(self, msg: c.Message, now: float) -> None:
        if not isinstance(msg, c.Seg):
            self.speed = 0.0                  # markers are junctions the plan stops at
        if isinstance(msg, c.Seg):
            here = (msg.curve, msg.index)
            if self._reset_armed and self._at(self.cfg.reset_at_segment, here):
                self._reset_armed = False
                self.reboots += 1
                return self._boot(now)
            if self._idle_armed and self._at(self.cfg.idle_at_segment, here):
                self._idle_armed = False      # a firmware that loses its queue and says nothing of it
                self._halt_motion(freeze=True)
                self.rx_job, self.state, self.done = None, IDLE, False
                return self._status(now)
            if self._mute_armed and self._at(self.cfg.mute_at_segment, here):
                self._mute_armed = False
                self.mute_until = now + self.cfg.mute_s
            if msg.saw_on and not self.saw_on:
                self.dwell_left = self.cfg.saw_spinup_s
            self.saw_on = msg.saw_on
            target = self.axes.to_mm((msg.x, msg.y, msg.z))
            self.seg = Line.between(self.pos, target, msg.feed_um_s / 1000.0, self.axes)
            self.seg_info = (msg.curve, msg.index, msg.saw_on)
            self._plan_move(self.seg, self.speed)
        elif isinstance(msg, c.JobEnd):
            self.saw_on, self.done, self.state, self.seg_info = False, True, IDLE, None
            self._status(now)
        elif isinstance(msg, c.CurveBegin):
            self._curve_segments[msg.curve] = msg.n_segments
        # JobBegin, CurveEnd: checked on arrival, nothing to do here
