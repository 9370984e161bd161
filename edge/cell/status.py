"""What the cell shows the line: the Modbus status map (edge/cell/status_server.py) and systemd's STATUS= line."""

from __future__ import annotations

from .machine import CURVES, curve_of
from .status_server import StatusSnapshot, line_codes


def status_text(cell) -> str:
    text = f"{cell.state} cycles={cell.cycles_completed}"
    if cell.state in ("fault", "resetting"):
        text += f" fault={cell.last_fault}"
    if cell.cycle_id is not None:
        text += f" cycle={cell.cycle_id}"
    return text


class StatusPublisher:
    def __init__(self, server, notifier):
        self.server = server
        self.notifier = notifier
        self._heartbeat = 0
        self._line = ""

    def publish(self, cell, force: bool = False, tick: bool = False) -> None:
        """``tick``: once per main-loop tick, the only call that counts the heartbeat (register 7)."""
        if tick:
            self._heartbeat = (self._heartbeat + 1) & 0xFFFF
        io = cell.io
        inputs = (io.estop_ok, io.guard_closed, io.fixture_clamped, io.push_rod_retracted, io.push_rod_extended)
        if not (cell.io_ok and cell.interlocks.connected):  # a reading from a lost link is not shown as safe
            inputs = (False,) * len(inputs)
        bits = sum(int(v) << i for i, v in enumerate((*inputs, cell.interlocks.connected, cell.mcu.connected)))
        curve = curve_of(cell.state)
        if self.server is not None:
            packml, cell_state, fault_no = line_codes(cell.state, cell.last_fault, cell.boot_latch, cell.fault_before)
            self.server.publish(StatusSnapshot(
                packml_state=packml, cell_state=cell_state,
                curve=CURVES.index(curve) + 1 if curve else 0, cycles_completed=cell.cycles_completed,
                cycles_faulted=cell.cycles_faulted, fault_number=fault_no,
                heartbeat=self._heartbeat, interlock_bits=bits, cycle_id=cell.cycle_id or 0))
        text = status_text(cell)
        if force or text != self._line:
            self._line = text
            self.notifier.status(text)
