"""The MCU boundary: firmware_protocol's link seen as the daemon needs it.

A thin adapter: it opens ``firmware_protocol.link.McuLink`` with the config,
turns the link's ``McuError`` (which must not import edge) into the cell's
``McuFault`` with the same code, and gives the axis soft limits of the
handshake as ``((x_min, x_max), (y_min, y_max), (z_min, z_max))`` for the
motion planner's check. ``stop()`` never raises. Every open sends STOP as soon
as the port is up: whatever the MCU was doing, a new host stops it first
(``status_at_open`` is what it reported before that STOP took effect).

Nothing here waits on the line once the loop runs: the operator's reset is
timed steps of the cell's ``resetting`` state, ``begin_reset()`` (a new link
if needed, STOP, a fresh handshake and CLEAR begun) then ``reset_step()``
every tick until it returns True; the link's own timers raise
``handshake_failed`` / ``clear_failed`` through ``poll``, the cell's deadline
bounds the whole. ``prepare()`` checks and encodes a job in the vision
worker, so sending it costs the tick nothing but the hand-over.

Fault codes: the link's own (``mcu_reset``, ``mcu_fault_<code>``,
``link_lost``, ``link_timeout``, ``job_rejected``, ``mcu_busy``,
``handshake_failed``, ...), and ``mcu_open_failed``.
"""

from __future__ import annotations

from typing import Any

from edge.config import McuSection
from edge.errors import EdgeError
from edge.logs import get_logger

log = get_logger("edge.cell.mcu")


class McuFault(EdgeError):
    """The motion controller or its link failed: the saw is stopped and the cycle faults."""


def _limits_of(info: Any):
    axes = getattr(info, "axes", None)
    if axes is not None and hasattr(axes, "x"):
        return tuple((a.min_mm, a.max_mm) for a in (axes.x, axes.y, axes.z))
    limits = getattr(info, "soft_limits_mm", None) or getattr(info, "limits_mm", None)
    if limits is not None:
        return tuple((float(lo), float(hi)) for lo, hi in limits)
    return None


class Mcu:
    def __init__(self, cfg: McuSection):
        self.cfg = cfg
        self._link = None
        self.info = None
        self.limits = None
        self.status_at_open = None

    @property
    def is_open(self) -> bool:
        return self._link is not None

    @property
    def connected(self) -> bool:
        """Open, its port up and the MCU heard lately: the status map's "MCU connected", a start's need."""
        return self._link is not None and self._link.connected

    def _wrap(self, exc: Exception) -> McuFault:
        return McuFault(getattr(exc, "code", "mcu_failed"), getattr(exc, "message", str(exc)))

    def _connect(self):
        """A new link: port open, STOP on the line before anything else, the handshake begun."""
        from firmware_protocol.errors import McuError
        from firmware_protocol.link import McuLink
        self.close()
        link = McuLink(self.cfg.port, self.cfg.baudrate, heartbeat_s=self.cfg.heartbeat_s,
                       ack_timeout_s=self.cfg.ack_timeout_s)
        try:
            link.connect()
        except McuError as exc:
            raise self._wrap(exc) from exc
        except OSError as exc:
            raise McuFault("mcu_open_failed", f"{self.cfg.port}: {exc}") from exc
        link.stop()
        self._link = link
        return link

    def open(self, timeout_s: float = 5.0) -> None:
        """At start-up (before the loop runs): connect and wait for the handshake."""
        import time
        link = self._connect()
        end = time.monotonic() + timeout_s
        try:
            while not link.handshake_done:
                self._call("poll", 0.02)
                if time.monotonic() > end:
                    raise McuFault("handshake_failed", f"no handshake with the MCU on {self.cfg.port}")
        except McuFault:
            self.close()
            raise
        self.status_at_open = link.status
        self._took_handshake()

    @property
    def axis_speeds_mm_s(self) -> tuple[float, ...] | None:
        """x, y, z top speeds (the link's axes), once handshaken."""
        axes = getattr(self.info, "axes", None)
        return tuple(a.max_speed_mm_s for a in axes) if axes is not None else None

    def _took_handshake(self) -> None:
        self.info = self._link.info
        self.limits = _limits_of(self.info)

    def _call(self, name: str, *args):
        from firmware_protocol.errors import McuError
        if self._link is None:
            raise McuFault("link_lost", "the MCU link is not open")
        try:
            return getattr(self._link, name)(*args)
        except McuError as exc:
            raise self._wrap(exc) from exc
        except OSError as exc:
            raise McuFault("link_lost", f"{self.cfg.port}: {exc}") from exc

    def status(self):
        """The latest status without pumping (None when not open)."""
        return self._link.status if self._link is not None else None

    def prepare(self, job):
        """Checks and frames, off the main loop (the vision worker calls it)."""
        return self._call("prepare_job", job)

    def start_job(self, job) -> None:
        self._call("start_job", job)

    def poll(self, timeout_s: float):
        return self._call("poll", timeout_s)

    # ------------------------------------------------------------ the operator's reset, in steps

    def begin_reset(self) -> None:
        if self._link is None:
            self._connect()
        self._call("begin_clear", self.cfg.clear_timeout_s)

    @property
    def reset_phase(self) -> str:
        if self._link is None:
            return "not connected"
        return "clear" if self._link.handshake_done else "handshake"

    def reset_step(self) -> bool:
        """True once the MCU is cleared (the cell pumps the link every tick)."""
        if self._link is None:
            raise McuFault("link_lost", "the MCU link closed during the reset")
        if not self._link.clear_done:
            return False
        self._took_handshake()
        return True

    def stop(self) -> None:
        if self._link is None:
            return
        try:
            self._link.stop()
        except Exception as exc:  # noqa: BLE001 - stop() must never raise
            log.error("mcu_stop_failed", error=str(exc))

    def close(self) -> None:
        if self._link is not None:
            try:
                self._link.close()
            except Exception:  # noqa: BLE001
                pass
            self._link = None
