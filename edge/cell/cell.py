"""The cell: one tick of the state machine, the one fault path, and what the steps share.

Each tick (edge/cell/loop.py calls it at ``cell.tick_hz``): poll the
interlocks; pump the MCU link (no waiting); refuse to go on when the journal
cannot be written; check the inputs the state needs; run the state's step;
check its deadline; publish. Everything a state does is in machine.STATES and
edge/cell/steps.py; the devices (interlocks, MCU, vision worker, journal
writer, disk, status) are handed in, so a test can drive the cell with fakes.

The fault path cannot fail: STOP to the MCU, safe outputs, the state set to
fault (and published), and only then the log and the journal, best effort.
Nothing leaves fault but the operator's reset, through ``resetting``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

from edge.config import CellConfig
from edge.errors import EdgeError
from edge.logs import get_logger

from .faults import BOOT_LATCH, CellFault
from .interlocks import IoState
from .machine import build_machine, spec_of
from .status import StatusPublisher, status_text
from .vision import in_thread
from .volume import prune_bundles

log = get_logger("edge.cell")

NEED_FAULT = {"estop_ok": "estop", "guard_closed": "guard_open", "fixture_clamped": "fixture_released",
              "push_rod_retracted": "push_rod_moved"}
NEED_TEXT = {"estop_ok": "e-stop pressed (or its circuit broken)", "guard_closed": "guard opened",
             "fixture_clamped": "the fixture released", "push_rod_retracted": "the push rod left its retracted switch"}
# A start is refused while a journal write has waited this long (a healthy one takes milliseconds): the
# writes of the cycle before must be in before a new one begins. Mid-cycle, journal.stall_s decides.
START_JOURNAL_LAG_S = 0.25


@dataclass
class Devices:
    interlocks: Any   # edge.cell.interlocks.Interlocks
    mcu: Any          # edge.cell.mcu.Mcu
    vision: Any       # edge.cell.vision.VisionWorker
    journal: Any      # edge.cell.journal_writer.JournalWriter
    volume: Any       # edge.cell.volume.Volume
    status: StatusPublisher


class Cell:
    def __init__(self, cfg: CellConfig, dev: Devices, *, initial: str = "idle", next_cycle_id: int = 1,
                 counts: tuple[int, int] = (0, 0), clock=time.monotonic):
        self.cfg = cfg
        self.clock = clock
        self.log = log
        self.dev = dev
        self.interlocks, self.mcu, self.vision = dev.interlocks, dev.mcu, dev.vision
        self.journal, self.volume = dev.journal, dev.volume
        self.io = IoState()
        self.io_ok = False
        self.mcu_status = None
        self.cycle_id: int | None = None
        self.next_cycle_id = next_cycle_id
        self.cycles_completed, self.cycles_faulted = counts
        self.last_fault: str | None = None
        self.fault_before: str | None = None  # last_fault before the latest one
        self.boot_latch = False  # the latest fault is the MCU's boot latch outside a cycle: no fault to the line
        self.deadline: float | None = None
        self.phase = ""
        self.bundle = self.job = self.job_commit = self.vision_result = None
        self.job_planned_s = 0.0
        self.vision_t0 = 0.0
        self.timing: dict = {}
        self._noted: str | None = None
        self._top = initial
        self._pruning = None
        self.machine = build_machine(self, initial=initial)
        self.apply_outputs()

    # ------------------------------------------------------------ the tick

    def tick(self) -> None:
        try:
            self._tick()
        except EdgeError as exc:
            self.fault(exc.code, exc.message)
        except Exception as exc:  # noqa: BLE001 - a bug must still stop the saw
            log.exception("internal_error")
            self.fault("internal_error", f"{type(exc).__name__}: {exc}")
        self.publish(tick=True)

    def _tick(self) -> None:
        spec = spec_of(self.state)
        in_fault = spec.name == "fault"
        try:
            self.io = self.interlocks.poll()
            self.io_ok = True
        except EdgeError as exc:
            if not in_fault:
                raise
            self.io_ok = False
            self.note_in_fault(exc.code, exc.message)
        if not in_fault:  # before the MCU is pumped: not one more segment of a job once an interlock says no
            err = self.journal.error
            if err:
                raise CellFault("journal_failed", f"the journal cannot be written: {err}")
            for need in spec.needs:
                if not getattr(self.io, need):
                    raise CellFault(NEED_FAULT[need], f"{NEED_TEXT[need]} during {self.state}")
        self._pump_mcu(in_fault)
        state = self.state
        spec.on_tick(self)
        self.apply_outputs()  # the table's outputs are functions of the cell: what they read moves within a state
        if self.state == state and self.deadline is not None and self.clock() > self.deadline:
            raise spec.on_deadline(self)

    def _pump_mcu(self, in_fault: bool) -> None:
        if not self.mcu.is_open:
            self.mcu_status = None
            return
        try:
            self.mcu_status = self.mcu.poll(0.0)
        except EdgeError as exc:
            if not in_fault:
                raise
            self.note_in_fault(exc.code, exc.message)
            self.mcu.close()  # reopened by the operator's reset

    # ------------------------------------------------------------ the one fault path

    def fault(self, code: str, message: str) -> None:
        """Saw off, outputs safe, state fault; then log and journal, best effort. Never raises."""
        if self.state == "fault":
            self.note_in_fault(code, message)
            return
        for first in (self.mcu.stop, self.interlocks.safe_off, self.vision.cancel):  # saw off, outputs safe
            try:
                first()
            except Exception:  # noqa: BLE001 - each is written not to raise; if one does, the rest still run
                pass
        state, cycle = self.state, self.cycle_id
        self._latch(code, cycle)
        if cycle is not None:
            self.cycles_faulted += 1
        try:
            self.fail()
        except Exception:  # noqa: BLE001 - the state must be fault whatever a callback did
            self._force_fault()
        if self.state != "fault":
            self._force_fault()
        try:
            log.error("fault", code=code, message=message, state=state, cycle=cycle)
            self.journal.fault(cycle, state, code, message)
            if cycle is not None:
                self.prune_later()
        except Exception:  # noqa: BLE001 - best effort: the fault itself already happened
            pass

    def _force_fault(self) -> None:
        try:
            self.machine.set_state("fault", model=self)
        except Exception:  # noqa: BLE001
            self.state = "fault"
        self._top, self.deadline = "fault", None
        try:
            self.apply_outputs()
        except Exception:  # noqa: BLE001
            pass

    def _latch(self, code: str, cycle_id: int | None) -> None:
        self.fault_before, self.last_fault, self._noted = self.last_fault, code, code
        self.boot_latch = code == BOOT_LATCH and cycle_id is None

    def fault_at_start(self, cycle_id: int | None, code: str, message: str, journalled: bool = False) -> None:
        """The daemon starts in fault (the MCU got STOP when it was opened)."""
        self._latch(code, cycle_id)
        log.error("fault", code=code, message=message, state="startup", cycle=cycle_id)
        if not journalled:
            self.journal.fault(cycle_id, "startup", code, message)

    def note_in_fault(self, code: str, message: str) -> None:
        if code != self._noted:
            log.warning("while_in_fault", code=code, message=message, fault=self.last_fault)
            self._noted = code

    # ------------------------------------------------------------ machine callbacks

    def reset_allowed(self) -> bool:
        why = None
        if not self.io_ok or not self.interlocks.connected:
            why = "no connection to the I/O"
        elif not self.io.safe:
            why = "e-stop or guard not safe"
        elif not self.io.push_rod_retracted:
            why = "push rod not retracted"
        elif self.journal.error:
            why = f"the journal cannot be written: {self.journal.error}"
        elif self.volume_low():
            why = self.volume_text()
        if why:
            log.warning("reset_refused", reason=why, fault=self.last_fault)
            return False
        log.info("reset", fault=self.last_fault)
        self.cycle_id = None
        self._noted = None
        return True

    def on_state_change(self) -> None:
        spec = spec_of(self.state)
        if self.cycle_id is not None and self.state != "fixture_check":
            self.journal.state(self.cycle_id, self.state)
        log.info("state", state=self.state, cycle=self.cycle_id)
        if spec.name != self._top:
            self._top = spec.name
            self.restart_deadline()
            if spec.on_enter:
                spec.on_enter(self)
        self.apply_outputs()
        self.publish(force=True)

    def restart_deadline(self) -> None:
        spec = spec_of(self.state)
        self.deadline = self.clock() + spec.deadline_s(self) if spec.deadline_s else None

    def apply_outputs(self) -> None:
        self.interlocks.set_outputs(spec_of(self.state).outputs(self))

    def publish(self, force: bool = False, tick: bool = False) -> None:
        try:
            self.dev.status.publish(self, force, tick)
        except Exception:  # noqa: BLE001 - the status map is a view; it never stops the loop
            log.exception("publish_failed")

    def status_text(self) -> str:
        return status_text(self)

    # ------------------------------------------------------------ what the steps share

    def not_ready_reason(self) -> str | None:
        if not self.io.safe:
            return "e-stop or guard not safe"
        if not self.io.push_rod_retracted:
            return "push rod not retracted"
        if not self.mcu.connected:
            return "motion controller not connected"
        if self.journal.behind(START_JOURNAL_LAG_S):  # a start adds writes: the last ones must be in
            return "the journal cannot be written"
        return None

    def volume_low(self) -> bool:
        return self.volume.free_mb() < self.cfg.journal.min_free_mb

    def volume_text(self) -> str:
        return (f"{self.volume.free_mb():.0f} MB free in {self.cfg.cell.state_dir}, below journal.min_free_mb "
                f"{self.cfg.journal.min_free_mb:g}: free space, then press reset")

    def begin_cycle(self) -> None:
        self.cycle_id, self.next_cycle_id = self.next_cycle_id, self.next_cycle_id + 1
        self.journal.begin_cycle(self.cycle_id, "fixture_check")

    def complete_cycle(self) -> None:
        self.journal.timing(self.cycle_id, self.timing)
        self.journal.complete(self.cycle_id)
        self.cycles_completed += 1
        log.info("cycle_completed", cycle=self.cycle_id, cycle_count=self.cycles_completed)
        self.prune_later()
        self.cycle_id = None

    def prune_later(self) -> None:
        """Retention of the cycles past journal.keep_cycles, off the main loop: their plan and job JSON
        (a queued journal write, like any), and their bundles (one pass at a time; the current cycle's stays)."""
        self.journal.forget_old_json(self.cfg.journal.keep_cycles)
        if self._pruning is not None and not self._pruning.done():
            return
        j = self.cfg.journal
        keep = frozenset({self.cycle_id} if self.cycle_id is not None else ())
        self._pruning = in_thread(prune_bundles, self.cfg.bundle_root, j.keep_cycles, j.max_bundle_mb, keep,
                                  name="cell-prune")
