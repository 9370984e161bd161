"""The host's serial line (transport): the port, its reopening after a failure, timed writes, STOP.

``Port`` owns the pyserial object and nothing of the protocol's state: it
opens and reopens the port, writes frames (keeping the time the line will be
free again, so the session can tell when a frame has arrived) only while the
line can take them, so a line that stops draining puts writes off instead of
stalling the caller and is lost after OUT_STALL_S, reads what is waiting
without blocking, and sends STOP ahead of anything queued. One lock
(``lock``) serialises writes; ``stop`` may come from any thread. A failed
read or write closes the port and calls ``on_lost`` (the session abandons
its job and reports ``link_lost``).
"""

from __future__ import annotations

import logging
import select
import threading
import time
from collections import Counter
from typing import Callable, Optional

import serial
from serial.urlhandler import protocol_socket

from . import codec as c
from .errors import McuError

log = logging.getLogger("firmware_protocol.link")

OUT_STALL_S = 1.0  # writes put off this long, the line never ready for more: the line is lost
# A write is made only when the line can take more (select), so it waits at most while the rest of one
# frame (< 100 bytes) finds room, the moment a line stops draining; this bounds that wait.
WRITE_TIMEOUT_S = 0.1
# socket:// (a serial server on the cell's network, which answers a connect in milliseconds): pyserial's
# own connect timeout (5 s; its only use is the connect) would hold the caller's loop that long, every
# reconnect, while a peer drops the attempts. pyserial is pinned (==3.5): the name is checked here.
SOCKET_CONNECT_TIMEOUT_S = 0.05
if not hasattr(protocol_socket, "POLL_TIMEOUT"):
    raise ImportError("pyserial's socket:// connect timeout (protocol_socket.POLL_TIMEOUT) has moved")
protocol_socket.POLL_TIMEOUT = SOCKET_CONNECT_TIMEOUT_S


class Port:
    def __init__(self, url: str, baudrate: int, *, counters: Counter, on_lost: Callable[[Exception], None],
                 reconnect_s: float = 0.5,
                 serial_factory: Callable[..., serial.SerialBase] = serial.serial_for_url):
        self.url, self.baudrate = url, baudrate
        self.counters = counters
        self.on_lost = on_lost
        self.reconnect_s = reconnect_s
        self._factory = serial_factory
        self.byte_s = 10.0 / baudrate
        self.lock = threading.RLock()
        self.splitter = c.LineSplitter()
        self._ser: Optional[serial.SerialBase] = None
        self.last_tx_t = self.line_free_t = 0.0
        self.lost_since: Optional[float] = None
        self._last_reopen_t = -1e9
        self._put_off_since: Optional[float] = None

    @property
    def is_open(self) -> bool:
        return self._ser is not None

    def open(self) -> None:
        try:
            ser = self._factory(self.url, baudrate=self.baudrate, timeout=0.005, write_timeout=WRITE_TIMEOUT_S)
        except (serial.SerialException, OSError, ValueError) as err:
            raise McuError("link_lost", f"cannot open {self.url}: {err}") from err
        with self.lock:
            self._ser = ser
            self._put_off_since = None
        self.splitter.reset()
        now = time.monotonic()
        self.last_tx_t = self.line_free_t = now
        self.lost_since = None

    def try_reopen(self, now: float, force: bool = False) -> bool:
        """Reopen a failed port, at most every ``reconnect_s`` unless forced; True when it is open again."""
        if not force and now - self._last_reopen_t < self.reconnect_s:
            return False
        self._last_reopen_t = now
        try:
            self.open()
        except McuError:
            return False
        log.info("serial port %s reopened", self.url)
        return True

    def close(self) -> None:
        with self.lock:
            if self._ser is not None:
                try:
                    self._ser.close()
                except Exception:  # noqa: BLE001 - closing a dead port must not raise
                    pass
                self._ser = None

    def _fail(self, err: Exception) -> None:
        log.warning("serial port %s failed: %s", self.url, err)
        self.close()
        self.lost_since = time.monotonic()
        self.on_lost(err)

    def _line_ready(self) -> bool:
        """Whether the OS takes more for the line now (a transport without a descriptor: assumed so)."""
        try:
            fd = self._ser.fileno()
        except Exception:  # noqa: BLE001 - loop:// and the like have none
            return True
        try:
            return bool(select.select([], [fd], [], 0)[1])
        except (OSError, ValueError):
            return True  # let the write find out and report it

    def write(self, data: bytes, force: bool = False) -> bool:
        """Write a frame now, or put it off (False) while the line takes nothing more, so a write does not
        wait on a line that stopped draining; put off for OUT_STALL_S, the line is lost. ``force`` (STOP)
        writes regardless."""
        with self.lock:
            if self._ser is None:
                return False
            if not force and not self._line_ready():
                now = time.monotonic()
                if self._put_off_since is None:
                    self._put_off_since = now
                elif now - self._put_off_since > OUT_STALL_S:
                    self._fail(serial.SerialTimeoutException(f"the line has taken nothing for {OUT_STALL_S} s"))
                return False
            self._put_off_since = None
            try:
                self._ser.write(data)
            except (serial.SerialException, OSError) as err:
                self._fail(err)
                return False
            now = time.monotonic()
            self.last_tx_t = now
            self.line_free_t = max(now, self.line_free_t) + len(data) * self.byte_s
            self.counters["bytes_sent"] += len(data)
            return True

    def read(self, wait: bool) -> bytes:
        """What is waiting; with ``wait`` up to the port's 5 ms timeout for at least a byte."""
        ser = self._ser
        if ser is None:
            return b""
        try:
            waiting = ser.in_waiting
            if waiting or wait:
                return ser.read(max(1, waiting))
            return b""
        except (serial.SerialException, OSError) as err:
            self._fail(err)
            return b""

    def send_stop(self, flush: bool) -> bool:
        stop = c.encode(0, c.Stop())
        with self.lock:
            if self._ser is None:
                log.error("STOP not sent: serial port %s is down", self.url)
                return False
            if flush or not self._line_ready():
                try:      # drop what the OS still holds so STOP goes out first (and finds room)
                    self._ser.reset_output_buffer()
                except Exception:  # noqa: BLE001 - not every transport can
                    pass
            # the leading newline ends any half-sent frame, so STOP is never merged into it
            if not self.write(b"\n" + stop * 3, force=True):
                log.error("STOP write to %s failed", self.url)
                return False
            self.counters["stops_sent"] += 1
            return True
