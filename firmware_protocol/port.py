"""The host's serial line (transport): the port, its reopening after a failure, timed writes, STOP.

``Port`` owns the pyserial object and nothing of the protocol's state: it
opens and reopens the port, writes frames (keeping the time the line will be
free again, so the session can tell when a frame has arrived), reads what is
waiting without blocking, and sends STOP ahead of anything queued. One lock
(``lock``) serialises writes; ``stop`` may come from any thread. A failed
read or write closes the port and calls ``on_lost`` (the session abandons
its job and reports ``link_lost``).
"""

from __future__ import annotations

import logging
import threading
import time
from collections import Counter
from typing import Callable, Optional

import serial

from . import codec as c
from .errors import McuError

log = logging.getLogger("firmware_protocol.link")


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

    @property
    def is_open(self) -> bool:
        return self._ser is not None

    def open(self) -> None:
        try:
            # A write waits only when the kernel's buffer is full, which the streaming window never fills
            # (32 frames, about 2 KB): then the line has stopped draining, and after this wait it is link_lost.
            # That wait (0.5 s) is the one place poll() can stall; writes that never wait would need a check
            # of out_waiting before each frame.
            ser = self._factory(self.url, baudrate=self.baudrate, timeout=0.005, write_timeout=0.5)
        except (serial.SerialException, OSError, ValueError) as err:
            raise McuError("link_lost", f"cannot open {self.url}: {err}") from err
        with self.lock:
            self._ser = ser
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

    def write(self, data: bytes) -> bool:
        with self.lock:
            if self._ser is None:
                return False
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
            if flush:
                try:      # drop what the OS still holds so STOP goes out first
                    self._ser.reset_output_buffer()
                except Exception:  # noqa: BLE001 - not every transport can
                    pass
            # the leading newline ends any half-sent frame, so STOP is never merged into it
            if not self.write(b"\n" + stop * 3):
                log.error("STOP write to %s failed", self.url)
                return False
            self.counters["stops_sent"] += 1
            return True
