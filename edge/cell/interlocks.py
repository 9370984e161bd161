"""Interlocks over Modbus TCP: the cell's buttons, safety inputs, push rod and lights.

The I/O device (a PLC or remote I/O coupler) is read with pymodbus' client
once per main-loop tick (>= 50 Hz). Wiring convention: every safety input
reads 1 when safe, so a broken wire reads unsafe.

- Debounce: an input counts once it has been stable for ``debounce_ms``;
  but a safety input (e-stop healthy, guard closed) going unsafe counts at
  once, a trip must never wait. The fixture and the push rod's retracted
  switch are debounced (the saw shakes their sensors), yet a need that reads
  lost again and again must not pass for met: the time it reads lost adds
  up, met time drains it at half the rate, and ``debounce_ms`` of it is a
  loss (a sensor lost half the time trips within about four debounce times;
  a lone bounce never).
- Edges: the start and reset buttons act on their rising edge only; the
  first sample after a (re)connect sets the baseline, so a button held while
  the link came back does nothing.
- Heartbeat both ways: we bump a counter in a holding register of the I/O
  side every ``heartbeat_period_s``; the I/O side's own counter (an input
  register) must change within ``heartbeat_timeout_s``.
- A failed request, a refused one, an answer of the wrong length, a poll
  slower than ``timeout_s`` in all (its requests together) or a stale
  heartbeat raises ``InterlockError``; the link is then closed and reopened
  on a later poll, or at once by the fault path's ``safe_off``, which must
  reach the coils. The heartbeat's history outlives the reconnect: a counter
  frozen before it is still frozen after it.
- Each poll reads, then judges, then writes: the outputs go out only after
  the readings passed, and never with the push rod extending in a poll that
  read the e-stop or the guard unsafe.

Fault codes: ``modbus_lost`` (no connection or no answer),
``modbus_refused`` (the device answered with a Modbus exception: wrong map?),
``modbus_heartbeat`` (the I/O side's heartbeat stopped changing).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, fields, replace

from pymodbus.client import ModbusTcpClient
from pymodbus.exceptions import ModbusException, ModbusIOException

from edge.config import ModbusSection
from edge.errors import EdgeError

INPUTS = ("start", "reset", "estop_ok", "guard_closed", "fixture_clamped", "push_rod_retracted", "push_rod_extended")
SAFETY = ("estop_ok", "guard_closed")
CHATTER = ("fixture_clamped", "push_rod_retracted")  # debounced needs whose time lost adds up
CHATTER_DRAIN = 0.5  # time met drains the time lost at this rate
RECONNECT_EVERY_S = 0.5
OUTPUT_REFRESH_S = 0.5  # outputs are rewritten this often even when unchanged


class InterlockError(EdgeError):
    """The I/O side cannot be trusted: the cell faults."""


@dataclass(frozen=True)
class IoState:
    start: bool = False
    reset: bool = False
    estop_ok: bool = False
    guard_closed: bool = False
    fixture_clamped: bool = False
    push_rod_retracted: bool = False
    push_rod_extended: bool = False
    start_pressed: bool = False  # rising edge in this poll
    reset_pressed: bool = False

    @property
    def safe(self) -> bool:
        return self.estop_ok and self.guard_closed


@dataclass(frozen=True)
class Outputs:
    """All False is the safe state: push rod retracting, lights off, nothing claimed."""
    push_rod_extend: bool = False
    light_green: bool = False
    light_amber: bool = False
    light_red: bool = False
    cell_ready: bool = False
    cell_busy: bool = False
    cell_fault: bool = False


class InputFilter:
    """Debounce and edge detection, pure (time is passed in)."""

    def __init__(self, debounce_s: float):
        self.debounce_s = debounce_s
        self.reset()

    def reset(self) -> None:
        self._stable: dict[str, bool] | None = None
        self._pending: dict[str, tuple[bool, float]] = {}
        self._released_s: dict[str, float] = {}
        self._last: tuple[dict[str, bool], float] | None = None

    def _add_up(self, now_s: float) -> None:
        """Each interval since the last sample counts for the reading held through it."""
        last_raw, last_t = self._last
        dt = max(0.0, now_s - last_t)
        for name in CHATTER:
            if not self._stable[name]:
                self._released_s[name] = 0.0
            elif not last_raw[name]:
                self._released_s[name] = self._released_s.get(name, 0.0) + dt
            else:
                self._released_s[name] = max(0.0, self._released_s.get(name, 0.0) - CHATTER_DRAIN * dt)

    def forget_press(self, name: str) -> None:
        """A press of ``name`` under way (held, or not yet through the debounce) gives no edge: the button
        must be released and pressed again."""
        if self._stable is None or self._last is None:
            return
        self._stable[name] = self._last[0][name]
        self._pending.pop(name, None)

    def update(self, raw: dict[str, bool], now_s: float) -> IoState:
        if self._stable is None:  # baseline: no edges from the first sample
            self._stable = dict(raw)
            self._last = (dict(raw), now_s)
            return IoState(**self._stable)
        self._add_up(now_s)
        self._last = (dict(raw), now_s)
        before = dict(self._stable)
        for name, value in raw.items():
            if value == self._stable[name]:
                self._pending.pop(name, None)
                continue
            if name in SAFETY and not value:  # trips count at once
                self._stable[name] = False
                self._pending.pop(name, None)
                continue
            if name in CHATTER and not value and self._released_s.get(name, 0.0) >= self.debounce_s - 1e-9:
                self._stable[name] = False  # released often enough, if never for long
                self._pending.pop(name, None)
                continue
            seen, since = self._pending.get(name, (value, now_s))
            if seen != value:
                since = now_s
            self._pending[name] = (value, since)
            if now_s - since >= self.debounce_s:
                self._stable[name] = value
                del self._pending[name]
        s = self._stable
        return IoState(**s, start_pressed=s["start"] and not before["start"],
                       reset_pressed=s["reset"] and not before["reset"])


class HeartbeatMonitor:
    """The peer's counter must change within ``timeout_s``; pure."""

    def __init__(self, timeout_s: float):
        self.timeout_s = timeout_s
        self.reset()

    def reset(self) -> None:
        self._value: int | None = None
        self._changed_at = 0.0

    def update(self, value: int, now_s: float) -> bool:
        """True while the peer is alive."""
        if value != self._value:
            self._value, self._changed_at = value, now_s
            return True
        return now_s - self._changed_at <= self.timeout_s


class Interlocks:
    """The Modbus TCP client for the cell's I/O map (one instance, main-loop thread only)."""

    def __init__(self, cfg: ModbusSection, clock=time.monotonic):
        self.cfg = cfg
        self.clock = clock
        self.filter = InputFilter(cfg.debounce_ms / 1000.0)
        self.heartbeat = HeartbeatMonitor(cfg.heartbeat_timeout_s)
        addrs = [getattr(cfg.inputs, n) for n in INPUTS]
        self._in_base, self._in_count = min(addrs), max(addrs) - min(addrs) + 1
        self._client: ModbusTcpClient | None = None
        self._next_connect_s = 0.0
        self._outputs = Outputs()
        self._written: Outputs | None = None
        self._written_at = 0.0
        self._pc_beat = 0
        self._beat_at = 0.0
        self.last: IoState = IoState()

    @property
    def connected(self) -> bool:
        return self._client is not None

    def connect(self) -> None:
        self.close()
        client = ModbusTcpClient(self.cfg.host, port=self.cfg.port, timeout=self.cfg.timeout_s, retries=0)
        if not client.connect():
            client.close()
            raise InterlockError("modbus_lost", f"cannot connect to the I/O at {self.cfg.host}:{self.cfg.port}")
        self._client = client
        self.filter.reset()
        # The heartbeat's history is kept: a counter still frozen after a reconnect is still a fault.
        self._written = None

    def close(self) -> None:
        if self._client is not None:
            self._client.close()
            self._client = None

    def set_outputs(self, outputs: Outputs) -> None:
        """Takes effect at the next poll (within one tick)."""
        self._outputs = outputs

    def forget_press(self, button: str) -> None:
        """The cell is ready for a start (or a reset) from now on: one pressed before is not one."""
        self.filter.forget_press(button)

    def _check(self, response, what: str, field: str | None = None, count: int = 0):
        if response.isError():
            raise InterlockError("modbus_refused", f"the I/O device refused {what}: {response}")
        got = len(getattr(response, field, None) or ()) if field else count
        if got < count:
            raise InterlockError("modbus_refused", f"the I/O device answered {what} with {got} values, not {count}: "
                                 "wrong map?")
        return response

    def poll(self) -> IoState:
        now = self.clock()
        if self._client is None:
            if now < self._next_connect_s:
                raise InterlockError("modbus_lost", "no connection to the I/O (retrying)")
            self._next_connect_s = now + RECONNECT_EVERY_S
            self.connect()
        try:
            state = self._exchange(now)
        except InterlockError:
            self.close()
            self._next_connect_s = now + RECONNECT_EVERY_S
            raise
        except Exception as exc:  # noqa: BLE001 - pymodbus, the socket, or an answer of the wrong shape
            self.close()
            self._next_connect_s = now + RECONNECT_EVERY_S
            if isinstance(exc, (ModbusIOException, TimeoutError)) and self.clock() - now >= 0.9 * self.cfg.timeout_s:
                # no answer in what the poll had left: the device is too slow, not gone
                raise InterlockError("modbus_lost", f"the I/O at {self.cfg.host}:{self.cfg.port} took longer than "
                                     f"modbus.timeout_s {self.cfg.timeout_s:g} s to answer one poll "
                                     f"({type(exc).__name__})") from exc
            raise InterlockError("modbus_lost", f"I/O at {self.cfg.host}:{self.cfg.port}: "
                                 f"{type(exc).__name__}: {exc}") from exc
        self.last = state
        return state

    def _in_time(self, started: float) -> None:
        """The whole poll within modbus.timeout_s: a device slow on every request stalls the loop too."""
        took = self.clock() - started
        if took > self.cfg.timeout_s:
            raise InterlockError("modbus_lost", f"the I/O at {self.cfg.host}:{self.cfg.port} took {took * 1000:.0f} ms "
                                 f"to answer one poll, more than modbus.timeout_s {self.cfg.timeout_s:g} s")

    def _left(self, c: ModbusTcpClient, started: float) -> None:
        """The next request gets what is left of the poll's modbus.timeout_s, not the whole of it again: so a
        poll of several requests ends within twice the timeout (pymodbus may wait one more receive beyond
        it on a reply that trickles in), not a timeout per request."""
        self._in_time(started)
        c.comm_params.timeout_connect = max(1e-3, self.cfg.timeout_s - (self.clock() - started))

    def _exchange(self, now: float) -> IoState:
        c, dev = self._client, self.cfg.device_id
        assert c is not None
        t0 = self.clock()  # after any reconnect: the connect has its own timeout
        self._left(c, t0)
        bits = self._check(c.read_discrete_inputs(self._in_base, count=self._in_count, device_id=dev),
                           "reading the inputs", "bits", self._in_count).bits
        raw = {n: bool(bits[getattr(self.cfg.inputs, n) - self._in_base]) for n in INPUTS}
        self._left(c, t0)
        beat = self._check(c.read_input_registers(self.cfg.registers.io_heartbeat, count=1, device_id=dev),
                           "reading its heartbeat", "registers", 1).registers[0]
        self._in_time(t0)
        # The readings are judged before anything is written: a heartbeat found frozen writes nothing, and
        # the push rod is not told to extend in the poll that read the e-stop or the guard unsafe.
        if not self.heartbeat.update(beat, now):
            raise InterlockError("modbus_heartbeat",
                                 f"the I/O side's heartbeat stopped changing for {self.cfg.heartbeat_timeout_s} s")
        state = self.filter.update(raw, now)
        out = self._outputs if state.safe else replace(self._outputs, push_rod_extend=False)
        if out != self._written or now - self._written_at >= OUTPUT_REFRESH_S:
            self._write_outputs(c, dev, out, t0)
            self._written, self._written_at = out, now
            self._in_time(t0)
        if now - self._beat_at >= self.cfg.heartbeat_period_s:
            self._pc_beat = (self._pc_beat + 1) & 0xFFFF
            self._left(c, t0)
            self._check(c.write_register(self.cfg.registers.pc_heartbeat, self._pc_beat, device_id=dev),
                        "our heartbeat")
            self._beat_at = now
            self._in_time(t0)
        return state

    def _write_outputs(self, c: ModbusTcpClient, dev: int, out: Outputs, started: float | None = None) -> None:
        # One request per run of adjacent coils (with the default map: one request).
        def write(first: int, values: list[bool]) -> None:
            if started is not None:  # within the poll: what is left of its timeout
                self._left(c, started)
            self._check(c.write_coils(first, values, device_id=dev), "the outputs")

        pairs = sorted((getattr(self.cfg.outputs, f.name), getattr(out, f.name)) for f in fields(Outputs))
        run: list[bool] = []
        start = pairs[0][0]
        for i, (addr, value) in enumerate(pairs):
            if run and addr != start + len(run):
                write(start, run)
                run, start = [], addr
            run.append(bool(value))
            if i == len(pairs) - 1:
                write(start, run)

    def safe_off(self) -> None:
        """Best effort, at once: every output to its safe state (used when faulting and at exit).

        A poll that failed has closed the link, and most Modbus faults come from one: the link is opened
        again here, once, rather than leaving the coils as they were (the push rod extending) until the
        next poll's reconnect. Bounded by modbus.timeout_s for the connect and again for the write."""
        self._outputs = Outputs(light_red=True, cell_fault=True)
        try:
            if self._client is None:
                self.connect()  # InterlockError when the device cannot be reached: nothing more to do
                self._next_connect_s = self.clock() + RECONNECT_EVERY_S  # the polls go on from this link
            c = self._client
            c.comm_params.timeout_connect = self.cfg.timeout_s  # a whole timeout, whatever a poll left
            self._write_outputs(c, self.cfg.device_id, self._outputs)
            self._written, self._written_at = self._outputs, self.clock()
        except (ModbusException, OSError, InterlockError):
            self.close()
