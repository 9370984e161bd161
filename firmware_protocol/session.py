"""The host side of PROTOCOL.md's session on a ``Port``: handshake, statuses, job streaming, STOP, CLEAR.

``McuLink(url, baudrate)`` with ``open()``, ``start_job()``, ``poll()``,
``stop()``, ``clear_fault()``, ``close()``. Readings and deviations a host
must know:

- The link has no thread: ``poll(timeout_s)`` pumps it (sends what the MCU's
  window allows, reads, retransmits, heartbeats). ``poll(0)`` never waits.
  A host that stops polling falls silent and the MCU's watchdog stops the
  machine; poll at least every ``heartbeat_s``. ``stop()`` is the one method
  safe from another thread.
- Every step that needs an answer also exists without waiting, for a host
  whose loop must not block: ``connect()`` opens the port and begins the
  handshake (``handshake_done`` once INFO and a status of this boot are in);
  ``start_job()`` always opens a fresh session (HELLO/INFO, which re-checks
  the boot id and restarts the sequence numbers at 1) and streams the job
  from the ``poll`` that sees it done; ``begin_clear()`` then ``clear_done``.
  Each fails through ``poll`` (``handshake_failed``, ``clear_failed``) after
  ``open_timeout_s`` / the clear's timeout. ``open()`` and ``clear_fault()``
  are the same steps, waited for.
- ``prepare_job(job)`` checks and encodes a job without touching the line or
  the session (a worker thread may call it); ``start_job`` takes the result.
- An MCU always boots latched in fault ``reset``: the first ``start_job`` is
  refused (``mcu_fault_reset``) until ``clear_fault()``, the operator's
  reset. A fault already latched when the link opens is not raised by
  ``poll`` (it is in ``status``); one that appears later is raised once as
  ``McuError('mcu_fault_<code>')``, then ``poll`` returns statuses with
  ``state == 'fault'``. A boot-id change is raised once as ``mcu_reset``, a
  failed port once as ``link_lost`` (the link then reopens the port by itself
  every ``reconnect_s``; while it is down ``poll`` returns the last status
  with state ``fault`` and fault_code ``link_lost``), a silent MCU once as
  ``link_timeout`` (with a job running, its STOP repeated as ``stop()``'s).
  Any of these abandons the job for good: nothing is ever resumed or resent.
  Errors seen in one pass are raised one per call, oldest first.
- ``stop()`` is not a fault: after it the MCU is ``stopped`` and the next
  ``start_job`` is the explicit new start. ``clear_fault()`` also unlocks it.
- Extras: ``query_status()`` (a status round trip, waited for),
  ``McuStatus.job_id`` / ``boot_id``, ``McuInfo.axes``, ``counters``.
"""

from __future__ import annotations

import itertools
import logging
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Callable, Optional, Union

import serial

from . import codec as c
from .axes import DEFAULT_AXES, Axes
from .errors import McuError
from .job import MotionJob, job_messages, validate_job
from .port import Port

log = logging.getLogger("firmware_protocol.link")

MAX_JOB_FRAMES = c.SEQ_RING // 2 - 1     # the duplicate/gap test needs half the ring
HELLO_RETRY_MAX_S = 0.64                 # the HELLO's repeat, doubled from hello_retry_s by each late INFO
QUERY_EVERY_S = 0.05                     # asking for a status after INFO, until one of this boot comes
CLEAR_EVERY_S = 0.1
MAX_WATCHDOG_MS = 1000                   # the longest MCU watchdog taken: a lost host stops the machine within 1 s


@dataclass(frozen=True)
class McuInfo:
    protocol_version: int
    buffer_slots: int
    limits_mm: dict                    # {"x": (min, max), "y": ..., "z": ...}
    max_feed_mm_s: float
    boot_id: str
    watchdog_s: float
    status_period_s: float
    axes: Axes = field(repr=False, default=DEFAULT_AXES)


@dataclass(frozen=True)
class McuStatus:
    state: str                         # idle | running | stopped | fault
    curve: Optional[str]
    segment: Optional[int]
    position_mm: tuple
    saw_on: bool
    fault_code: Optional[str]
    segments_acked: int
    segments_executed: int
    job_done: bool
    job_id: int = 0
    boot_id: str = ""
    # SEG frames taken as of the status itself (its own next_seq): a status older than the ACKs (the one that
    # announced the job lost on the line) says nothing of the job yet, so only this may judge it lost
    segments_acked_in_status: int = 0


UNKNOWN = McuStatus("fault", None, None, (float("nan"),) * 3, False, "not_open", 0, 0, False)


@dataclass(frozen=True)
class PreparedJob:
    """A checked job's frames (seq from 1) and the SEG frames before each."""
    job: MotionJob
    frames: tuple[bytes, ...]
    seg_before: tuple[int, ...]


class _Job:
    """The frames of one job and how far the MCU has taken them (go-back-N)."""

    def __init__(self, prepared: PreparedJob):
        self.job = prepared.job
        self.frames = list(prepared.frames)
        self.seg_before = prepared.seg_before   # SEG frames among frames[:i]
        self.acked = 0                 # frames the MCU confirmed (cumulative)
        self.acked_in_status = 0       # frames confirmed by the last STA's own next_seq
        self.sent = 0                  # frames sent at least once
        self.resend: set[int] = set()  # indices to send again
        self.resent: set[int] = set()  # indices sent more than once (no RTT sample from them)
        self.arrive_t = [0.0] * len(self.frames)
        self.done = False


class McuLink:
    def __init__(self, url: str, baudrate: int = 115200, *, axes: Axes = DEFAULT_AXES,
                 heartbeat_s: float = 0.2, ack_timeout_s: float = 0.1, open_timeout_s: float = 3.0,
                 silence_timeout_s: float = 1.0, reconnect_s: float = 0.5,
                 stop_repeat_s: float = 0.1, nak_margin_s: float = 0.002, max_in_flight: int = 8,
                 hello_retry_s: float = 0.08, rto_min_s: float = 0.04,
                 serial_factory: Callable[..., serial.SerialBase] = serial.serial_for_url):
        self.url, self.baudrate, self.axes = url, baudrate, axes
        self.heartbeat_s, self.ack_timeout_s = heartbeat_s, ack_timeout_s
        self.open_timeout_s, self.silence_timeout_s = open_timeout_s, silence_timeout_s
        self.stop_repeat_s = stop_repeat_s
        self.nak_margin_s = nak_margin_s
        self.max_in_flight = max_in_flight   # bounds how long a resend waits behind the backlog
        self.hello_retry_s = hello_retry_s
        self._hello_every_s = hello_retry_s
        # retransmission time-out, adapted to the measured ACK delay (Jacobson/Karels, as TCP
        # and Klipper do), between rto_min_s and ack_timeout_s
        self.rto_min_s, self._rto_s, self._srtt, self._rttvar = rto_min_s, ack_timeout_s, None, 0.0
        self.counters: Counter = Counter()
        self.port = Port(url, baudrate, counters=self.counters, on_lost=self._lost, reconnect_s=reconnect_s,
                         serial_factory=serial_factory)
        self._wlock = self.port.lock
        self._tokens = itertools.count(1)
        self.info: Optional[McuInfo] = None
        self._boot_id: Optional[str] = None
        self._raw: Optional[c.Status] = None
        self._statuses = 0                 # STA frames of this boot taken
        self._job: Optional[_Job] = None
        self._pending: Optional[PreparedJob] = None   # sent once the fresh session is up
        self._errors: list[McuError] = []
        self._fault_known: Optional[tuple[str, str]] = None
        self._wanted = False           # open()/connect() was called and close() was not
        self._handshaking = False      # HELLO sent, INFO not yet in
        self._hs_deadline: Optional[float] = None     # a handshake someone waits for (None: none, or no limit)
        self._hs_waiting = False       # INFO in or not: the handshake is not done until a status of this boot
        self._hello_t = -1e9
        self._hello_nonce = -1
        self._query_t = -1e9
        self._clear: Optional[dict] = None
        self._first_session = False    # the handshake after connect(): a fault latched before it is known
        self._stop_pending = False
        self._stop_token = 0  # the Q behind the first STOP of the series: its answer, or a later one, shows it
        self._stops = 0       # STOPs asked for so far: a start_job that saw one arrive does not start
        self._stop_t = -1e9
        self._last_rx_t = 0.0
        self._silent_reported = False
        self._free = 0                 # MCU queue slots free, as last reported
        self._stale = False

    # ================================================================ public API
    def connect(self) -> None:
        """Open the port and begin the handshake; ``handshake_done`` (or an error from ``poll``) follows."""
        self._wanted = True
        self.port.open()
        self._port_opened()
        self._first_session = True
        self._begin_handshake(limit=True)

    def open(self) -> McuInfo:
        """``connect`` and wait for the handshake; on failure the port is closed again before the error is
        raised (the port and the link hold each other: left open, its fds would wait for the cyclic GC)."""
        try:
            self.connect()
            self._wait_for(lambda: self.handshake_done, time.monotonic() + self.open_timeout_s + 0.5)
        except BaseException:
            self.close()
            raise
        return self.info

    @property
    def connected(self) -> bool:
        """The port open and the MCU heard within ``silence_timeout_s``: what a status display may call
        connected (a link that reported its loss once stays open, and wanted, until it is closed)."""
        return self._wanted and self.port.is_open and not self._silent_reported

    @property
    def handshake_done(self) -> bool:
        return not self._hs_waiting and self._raw is not None and self._raw.boot_id == self._boot_id

    def prepare_job(self, job: MotionJob) -> PreparedJob:
        """The host's checks and the frames, off the line (pure: safe from a worker thread)."""
        if self.info is None:
            raise McuError("not_open", "no handshake yet: the MCU's axes are unknown")
        validate_job(job, self.info.axes)
        msgs = job_messages(job, self.info.axes)
        if len(msgs) > MAX_JOB_FRAMES:
            raise McuError("job_rejected", f"{len(msgs)} frames; at most {MAX_JOB_FRAMES} per job")
        frames = tuple(c.encode(i + 1, m) for i, m in enumerate(msgs))
        seg_before = tuple(itertools.accumulate((isinstance(m, c.Seg) for m in msgs), initial=0))
        return PreparedJob(job, frames, seg_before)

    def start_job(self, job: Union[MotionJob, PreparedJob]) -> None:
        """Checks, then a fresh session; the frames go out from the ``poll`` that sees it up."""
        self._require_open()
        self._raise_pending()
        if (self._job is not None and self._job.frames and not self._job.done) or self._pending is not None:
            raise McuError("mcu_busy", "a job is still streaming or executing")
        st = self._raw
        if st is None:
            raise McuError("mcu_busy", "no status from the MCU yet")
        if st.state == "fault":
            raise McuError(f"mcu_fault_{st.fault}", f"MCU latched fault {st.fault}: "
                           "clear_fault() (the operator's reset) before a new job")
        if st.state == "running":
            raise McuError("mcu_busy", "MCU is still running")
        stops = self._stops
        prepared = job if isinstance(job, PreparedJob) else self.prepare_job(job)
        with self._wlock:
            if self._stops != stops:  # stop() from another thread while the job was checked and encoded
                raise McuError("mcu_busy", "STOP arrived while the job was being started: not started")
            self._stop_pending = False
            self._job = None
            self._pending = prepared
        self._begin_handshake(limit=True)   # fresh session: seq restarts at 1
        self._service(time.monotonic())

    def poll(self, timeout_s: float) -> McuStatus:
        if not self._wanted:
            raise McuError("not_open", "open() the link first")
        deadline = time.monotonic() + max(0.0, timeout_s)
        while True:
            self._pump(deadline)
            self._raise_pending()
            if time.monotonic() >= deadline:
                return self.status

    def query_status(self, timeout_s: float = 1.0) -> McuStatus:
        """Ask for a status and wait for the answer to this very query."""
        self._require_open()
        token = next(self._tokens)
        deadline = time.monotonic() + timeout_s
        next_ask = 0.0
        while time.monotonic() < deadline:
            if time.monotonic() >= next_ask:
                self.port.write(c.encode(0, c.Query(token)))
                next_ask = time.monotonic() + 0.25
            self._pump(min(deadline, next_ask), until=lambda: self._raw is not None and self._raw.token == token)
            self._raise_pending()
            if self._raw is not None and self._raw.token == token:
                return self.status
        raise McuError("link_timeout", f"no answer to status query within {timeout_s} s")

    def stop(self) -> None:
        """Immediate STOP; safe from any thread; never raises."""
        try:
            with self._wlock:
                self._stops += 1
                self._pending = None
                self._abandon("stop")
                self._send_stop(time.monotonic(), flush=True, repeat=True)
        except Exception:  # noqa: BLE001 - a STOP must never raise into the caller
            log.exception("STOP failed on %s", self.url)

    def begin_clear(self, timeout_s: float = 2.0) -> None:
        """The operator's reset, without waiting: a fresh handshake, then CLEAR until the MCU is idle."""
        self._require_open()
        if self._raw is not None and self._raw.state == "running" and self._raw.boot_id == self._boot_id:
            # CLEAR ends in idle, which a running job also reaches by finishing: never a reset over motion
            self.stop()
            said = "has not answered since it said it was running" if self._stale else "says it is still running"
            raise McuError("mcu_busy", f"the MCU {said}: STOP sent again; press reset once it has stopped")
        if not self.port.is_open:
            if self.port.try_reopen(time.monotonic(), force=True):
                self._port_opened()
            else:
                raise McuError("link_lost", "serial port is not available")
        self._errors.clear()
        self._begin_handshake(limit=True)
        self._clear = {"deadline": time.monotonic() + timeout_s, "next": 0.0, "seen": None, "done": False}

    @property
    def clear_done(self) -> bool:
        return self._clear is not None and self._clear["done"]

    def clear_fault(self, timeout_s: float = 2.0) -> McuStatus:
        """The operator's reset, waited for. Never called by the link."""
        self.begin_clear(timeout_s)
        self._wait_for(lambda: self.clear_done, time.monotonic() + timeout_s + 0.5)
        return self.status

    def close(self) -> None:
        self._wanted = False
        with self._wlock:
            self._pending = None
            self._abandon("closed")
            self.port.close()

    @property
    def status(self) -> McuStatus:
        st = self._raw
        if st is None:
            return UNKNOWN
        job = self._job
        mine = job is not None and st.job_id == job.job.job_id and st.boot_id == self._boot_id
        state, fault = st.state, st.fault
        if not self.port.is_open or self._stale:
            state, fault = "fault", "link_lost"
        return McuStatus(state, st.curve, st.segment, self.info.axes.to_mm((st.x, st.y, st.z)),
                         st.saw_on, fault, job.seg_before[job.acked] if job else 0,
                         st.executed if mine else 0, bool(mine and st.done), st.job_id, st.boot_id,
                         job.seg_before[job.acked_in_status] if job else 0)

    def __enter__(self) -> "McuLink":
        self.open()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ================================================================ session steps
    def _require_open(self) -> None:
        if not self._wanted:
            raise McuError("not_open", "open() the link first")

    def _wait_for(self, done: Callable[[], bool], deadline: float) -> None:
        """Pump until ``done()``; the step's own timer raises through ``poll`` before ``deadline``."""
        while True:
            self._pump(min(deadline, time.monotonic() + 0.05), until=lambda: done() or bool(self._errors))
            self._raise_pending()
            if done():
                return
            if time.monotonic() >= deadline:
                raise McuError("handshake_failed", f"no answer from the MCU on {self.url}")

    def _port_opened(self) -> None:
        self._last_rx_t = time.monotonic()
        self._silent_reported = False

    def _begin_handshake(self, limit: bool) -> None:
        self._handshaking = self._hs_waiting = True
        self._hello_t = -1e9
        self._hello_every_s = self.hello_retry_s
        self._hs_deadline = time.monotonic() + self.open_timeout_s if limit else None

    def _lost(self, err: Exception) -> None:
        with self._wlock:
            self._pending = None
            self._abandon("link_lost")
        self._stale = True                 # what we knew of the MCU is from before the loss
        self._error("link_lost", f"serial port {self.url} failed: {err}")

    def _send_stop(self, now: float, flush: bool, repeat: bool = False) -> None:
        """A STOP and a Q behind it; with ``repeat``, repeated until the answer to such a Q shows it stopped."""
        # a status already on the wire, or an unsolicited one, may predate the STOP's arrival: the answer
        # to a Q sent behind it cannot (the MCU decodes frames in order), so only that ends the repeats.
        # A repeat takes a new token but the series is judged by its first: with a round trip longer than
        # the repeat, the latest token's answer is always overtaken by the next repeat and the series would
        # never end. The token is set before the repeats are armed: the polling thread, reading a status
        # between the two, would otherwise hold it against the previous series' token and end them at once.
        token = next(self._tokens)
        if repeat:
            if not self._stop_pending:
                self._stop_token = token
            self._stop_pending = True
        self.port.send_stop(flush)
        self._stop_t = now
        self.port.write(c.encode(0, c.Query(token)))

    # ================================================================ pumping
    def _pump(self, deadline: float, until: Callable[[], bool] = lambda: False) -> None:
        """Read and service the link until ``deadline`` (at least one pass)."""
        first = True
        while first or time.monotonic() < deadline:
            first = False
            now = time.monotonic()
            if not self.port.is_open:
                if self._wanted and self.port.try_reopen(now):
                    self._port_opened()
                    self._begin_handshake(limit=False)   # quietly, for as long as it takes
                if not self.port.is_open:
                    time.sleep(max(0.0, min(0.02, deadline - now)))
                    continue
            data = self.port.read(wait=deadline - now > 0.001)
            now = time.monotonic()
            if data:
                self._receive(data, now)
            self._service(now)
            if self._errors or until():
                return

    def _receive(self, data: bytes, now: float) -> None:
        for item in c.decode_stream(self.port.splitter, data):
            if isinstance(item, c.FrameError):
                self.counters["bad_lines"] += 1
                continue
            msg = item.msg
            if msg.DIR != c.MCU:
                self.counters["bad_lines"] += 1      # an echo of our own frames
                continue
            self._last_rx_t = now
            self._silent_reported = False
            if isinstance(msg, c.Info):
                self._on_info(msg)
            elif isinstance(msg, c.Status):
                self._on_status(msg)
            elif isinstance(msg, c.Ack):
                self._on_ack(msg.next_seq, msg.free, now)
            elif isinstance(msg, c.Nak):
                self.counters["naks"] += 1
                self._on_ack(msg.expected, msg.free, now, nak=True)
            elif isinstance(msg, c.Boot):
                self._check_boot(msg.boot_id)

    def _on_info(self, info: c.Info) -> None:
        if not self._handshaking:
            return
        if info.version != c.PROTOCOL_VERSION:
            self._handshaking = self._hs_waiting = False
            return self._error("version_mismatch", f"MCU speaks protocol {info.version}, "
                               f"host {c.PROTOCOL_VERSION}")
        if info.nonce != self._hello_nonce:
            # answers an older HELLO, a newer one is on its way: the round trip is longer than the repeat (a
            # loaded host, a slow line), so wait longer before the next, or no answer is ever the latest's
            self._hello_every_s = min(2 * self._hello_every_s, HELLO_RETRY_MAX_S)
            return
        bad = [f"{a}_{k}" for a in ("x", "y", "z") for k in ("lead_um", "counts_per_rev") if getattr(info, f"{a}_{k}") <= 0]
        if bad or info.max_feed_um_s <= 0:
            self._handshaking = self._hs_waiting = False
            return self._error("axis_mismatch", f"MCU advertises axes no machine has: {', '.join(bad) or 'max_feed_um_s'} "
                               "not positive")
        unusable = self._unusable_info(info)
        if unusable:
            self._handshaking = self._hs_waiting = False
            return self._error("handshake_failed", unusable)
        theirs = self.axes.with_info(info)
        for mine, other in zip(self.axes, theirs):
            if (mine.lead_mm, mine.counts_per_rev) != (other.lead_mm, other.counts_per_rev):
                self._handshaking = self._hs_waiting = False
                return self._error("axis_mismatch", f"axis {mine.name}: MCU lead {other.lead_mm} mm "
                                   f"/ {other.counts_per_rev} counts, host {mine.lead_mm} mm / "
                                   f"{mine.counts_per_rev} counts")
        self._check_boot(info.boot_id)
        self._boot_id = info.boot_id
        self.info = McuInfo(info.version, info.buffer_slots,
                            {a.name.lower(): (a.min_mm, a.max_mm) for a in theirs},
                            theirs.max_feed_mm_s, info.boot_id, info.watchdog_ms / 1000,
                            info.status_ms / 1000, theirs)
        self._free = info.buffer_slots
        self._handshaking = False

    def _unusable_info(self, info: c.Info) -> str | None:
        """An INFO this host cannot work with: no buffer slot (no job could ever be sent), or a watchdog
        that two heartbeats do not fit in (every job would die of it) or longer than MAX_WATCHDOG_MS
        (docs/SAFETY.md: a silent host's machine stops within 1 s)."""
        if info.buffer_slots < 1:
            return "MCU advertises 0 buffer slots: no frame could be sent"
        if not 2000 * self.heartbeat_s < info.watchdog_ms <= MAX_WATCHDOG_MS:
            return (f"MCU watchdog {info.watchdog_ms} ms: must be longer than two host heartbeats "
                    f"({2000 * self.heartbeat_s:.0f} ms) and at most {MAX_WATCHDOG_MS} ms")
        return None

    def _check_boot(self, boot_id: str) -> None:
        if self._boot_id is not None and boot_id != self._boot_id:
            old, self._boot_id = self._boot_id, boot_id
            with self._wlock:
                self._pending = None
                self._abandon("mcu_reset")
            self._error("mcu_reset", f"MCU rebooted (boot id {old} -> {boot_id}); "
                        "the job is abandoned, clear_fault() after checking the machine")
            self._begin_handshake(limit=False)   # a new session, so status and seq make sense again

    def _on_status(self, st: c.Status) -> None:
        self._check_boot(st.boot_id)
        if st.boot_id != self._boot_id:
            return
        self._raw = st
        self._statuses += 1
        self._stale = False
        if st.state == "fault":
            if self._fault_known != (st.boot_id, st.fault):
                self._fault_known = (st.boot_id, st.fault)
                with self._wlock:
                    self._abandon(f"fault {st.fault}")
                # a reboot is reported as mcu_reset already; a fault latched before we came is
                # in the status, not raised
                if st.fault != "reset" and not self._first_session:
                    self._error(f"mcu_fault_{st.fault}", f"MCU latched fault {st.fault}")
        else:
            self._fault_known = None
        if self._stop_pending and st.state != "running" and st.token >= self._stop_token:
            self._stop_pending = False
        job = self._job
        if job is not None and st.job_id == job.job.job_id and st.done:
            job.done = True
        taken = self._on_ack(st.next_seq, st.free, time.monotonic())
        if job is not None and job.frames:
            job.acked_in_status = taken or 0  # None: another session's numbering, none of ours

    def _on_ack(self, next_seq: int, free: Optional[int], now: float, nak: bool = False) -> Optional[int]:
        """The job's frames the MCU has taken, as ``next_seq`` says; None when it is not of this job."""
        job = self._job
        if job is None or not job.frames:
            if free is not None:
                self._free = free
            return None
        idx = c.seq_diff(next_seq, 1)
        if not job.acked <= idx <= job.sent:
            return None                    # stale (an earlier session) or nonsense
        if free is not None:
            self._free = free
        if idx > job.acked and idx - 1 not in job.resent:
            self._rtt_sample(now - job.arrive_t[idx - 1])   # Karn: only frames sent once
        job.acked = idx
        job.resend = {i for i in job.resend if i >= idx}
        # A NAK names the first frame the MCU lacks; resend just that one, unless our
        # latest copy of it may still be on its way.
        if nak and idx < job.sent and now > job.arrive_t[idx] + self.nak_margin_s:
            job.resend.add(idx)
        return idx

    def _service(self, now: float) -> None:
        if not self.port.is_open:
            return
        self._service_handshake(now)
        if self._stop_pending and now - self._stop_t > self.stop_repeat_s:
            self._send_stop(now, flush=False)
        if now - self._last_rx_t > self.silence_timeout_s and not self._silent_reported:
            self._silent_reported = True
            with self._wlock:
                had_job = self._abandon("link_timeout") or self._pending is not None
                self._pending = None
            if had_job:  # repeated as stop()'s is: a silent MCU may still hear us, and a lost STOP is no stop
                self._send_stop(now, flush=True, repeat=True)
            self._error("link_timeout", f"no frame from the MCU for {self.silence_timeout_s} s")
        self._service_clear(now)
        self._stream(now)
        if now - self.port.last_tx_t >= self.heartbeat_s:
            self.port.write(c.encode(0, c.Heartbeat()))

    def _service_handshake(self, now: float) -> None:
        if self._handshaking and now - self._hello_t > self._hello_every_s:
            self._hello_t = now
            self._hello_nonce = next(self._tokens)
            self.port.write(c.encode(0, c.Hello(c.PROTOCOL_VERSION, self._hello_nonce)))
        elif self._hs_waiting and not self._handshaking:
            if self._raw is not None and self._raw.boot_id == self._boot_id:
                self._hs_waiting, self._hs_deadline = False, None
                self._first_session = False
                with self._wlock:  # the fresh session is up: the job goes out from here (unless stopped)
                    if self._pending is not None:
                        self._job, self._pending = _Job(self._pending), None
            elif now - self._query_t > QUERY_EVERY_S:   # INFO in, but no status of this boot yet: ask
                self._query_t = now
                self.port.write(c.encode(0, c.Query(next(self._tokens))))
        if self._hs_waiting and self._hs_deadline is not None and now > self._hs_deadline:
            self._handshaking = self._hs_waiting = False
            self._hs_deadline = None
            self._pending = None
            self._clear = None
            self._error("handshake_failed", f"no valid INFO/STA from the MCU on {self.url} "
                        f"within {self.open_timeout_s} s")

    def _service_clear(self, now: float) -> None:
        cl = self._clear
        if cl is None or cl["done"] or self._hs_waiting:
            return
        st = self._raw
        if cl["seen"] is not None and self._statuses != cl["seen"] and st is not None and st.state == "idle":
            self._fault_known = None
            self._errors.clear()
            with self._wlock:
                self._job = None
                self._stop_pending = False
            cl["done"] = True
            return
        if now > cl["deadline"]:
            self._clear = None
            return self._error("clear_failed", f"MCU still {st.state if st else 'silent'}"
                               f"{' (' + st.fault + ')' if st and st.fault else ''} after CLEAR")
        if now >= cl["next"]:
            cl["seen"], cl["next"] = self._statuses, now + CLEAR_EVERY_S
            self.port.write(c.encode(0, c.Clear()))

    def _stream(self, now: float) -> None:
        """Selective repeat: resend what is known or presumed lost, then new frames the window allows."""
        job = self._job
        if job is None or not job.frames or self._handshaking:
            return
        if job.sent > job.acked and now > job.arrive_t[job.acked] + self._rto_s:
            job.resend.add(job.acked)      # the oldest frame's ACK is overdue
            self.counters["ack_timeouts"] += 1
        for idx in sorted(job.resend):     # always allowed: their slots are already counted
            if not self._send_frame(job, idx):
                return
            job.resent.add(idx)
            self.counters["frames_resent"] += 1
        job.resend.clear()
        while job.sent < len(job.frames) and job.sent - job.acked < min(self._free, self.max_in_flight):
            if not self._send_frame(job, job.sent):
                return
            self.counters["frames_sent"] += 1
            job.sent += 1

    def _rtt_sample(self, sample_s: float) -> None:
        sample_s = max(0.0, sample_s)
        if self._srtt is None:
            self._srtt, self._rttvar = sample_s, sample_s / 2
        else:
            self._rttvar = 0.75 * self._rttvar + 0.25 * abs(self._srtt - sample_s)
            self._srtt = 0.875 * self._srtt + 0.125 * sample_s
        self._rto_s = min(self.ack_timeout_s, max(self.rto_min_s, self._srtt + 4 * self._rttvar))

    def _send_frame(self, job: _Job, idx: int) -> bool:
        with self._wlock:
            if self._job is not job or not job.frames:
                return False               # stop() abandoned it meanwhile: not one frame more
            if not self.port.write(job.frames[idx]):
                return False
            job.arrive_t[idx] = self.port.line_free_t
            return True

    def _abandon(self, why: str) -> bool:
        """Forget the rest of the job (caller holds _wlock). True if one was streaming."""
        job = self._job
        if job is None or job.done or not job.frames:
            return False
        log.warning("job %s abandoned after %d of %d frames: %s", job.job.job_id, job.acked,
                    len(job.frames), why)
        job.frames = []
        return True

    def _error(self, code: str, message: str) -> None:
        log.error("%s: %s", code, message)
        clearing = self._clear is not None and not self._clear["done"]
        if clearing and (code == "mcu_reset" or code.startswith("mcu_fault_")):
            return                         # what the operator's reset is there to clear
        if all(e.code != code for e in self._errors):
            self._errors.append(McuError(code, message))

    def _raise_pending(self) -> None:
        """The oldest error not yet raised, one per call: a fault and a reboot read in one pass are both
        reported (``_error`` queues no code twice, so a storm of one error stays one)."""
        if self._errors:
            raise self._errors.pop(0)
