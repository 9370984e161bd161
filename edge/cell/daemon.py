"""The cell daemon: one main loop at ``cell.tick_hz`` (>= 50 Hz) driving the state machine.

Each tick: poll the interlocks; on any unsafe input while working, STOP the
MCU at once (saw off), outputs to safe, fault; else do the current state's
step (pump the MCU link, follow the job's progress, run the push rod) and
publish the state (Modbus status map, systemd STATUS=). Capture and
planning run in a worker thread so the loop keeps polling meanwhile; their
results are dropped if the cycle faulted in between.

Never: a cut started or continued while an interlock says no; a fault left
without an operator's reset; a cut resumed after a crash (the journal makes
the daemon start in fault, ``unfinished_cycle``).

Fault codes detected here: see edge/cell/faults.py (estop, guard_open,
fixture_not_clamped, fixture_released, push_rod_timeout,
push_rod_not_retracted, unfinished_cycle, capture_plan_timeout,
mcu_incomplete, internal_error).
"""

from __future__ import annotations

import json
import signal
import threading
import time
from concurrent.futures import Future
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import cv2

from edge.config import CellConfig
from edge.errors import EdgeError
from edge.logs import get_logger

from . import devices
from .faults import FAULTS
from .interlocks import Interlocks, IoState, Outputs
from .jobtypes import job_to_json, segment_count
from .journal import Journal
from .machine import CURVES, WORKING, build_machine, curve_of, top_state
from .mcu import Mcu
from .motion import plan_motion
from .notify import Notifier
from .status_server import StatusServer, StatusSnapshot, line_codes

log = get_logger("edge.cell")

EXIT_OK, EXIT_STARTUP = 0, 1
OUTPUTS_BY_STATE = {
    "idle": Outputs(light_green=True, cell_ready=True),
    "working": Outputs(light_amber=True, cell_busy=True),
    "fault": Outputs(light_red=True, cell_fault=True),
}


def _in_thread(fn: Callable, *args) -> Future:
    """A daemon thread per task: a hung camera cannot block the next cycle's worker."""
    fut: Future = Future()

    def run():
        fut.set_running_or_notify_cancel()
        try:
            fut.set_result(fn(*args))
        except BaseException as exc:  # noqa: BLE001 - handed to the main loop
            fut.set_exception(exc)

    threading.Thread(target=run, name="cell-work", daemon=True).start()
    return fut


@dataclass
class Vision:
    """What the plan step hands to the cut."""
    bundle: Any
    plan: Any
    plan_text: str  # JSON, serialised in the worker so the main loop only writes it
    job: Any
    job_text: str
    timing_ms: dict


class Cell:
    def __init__(self, cfg: CellConfig, *, notifier: Notifier | None = None, clock=time.monotonic):
        self.cfg = cfg
        self.clock = clock
        self.notifier = notifier or Notifier()
        self.journal: Journal | None = None
        self.interlocks = Interlocks(cfg.modbus, clock=clock)
        self.mcu = Mcu(cfg.mcu)
        self.camera = None
        self.masks: devices.MaskSource | None = None
        self.status_server: StatusServer | None = None
        self.io = IoState()
        self.cycle_id: int | None = None
        self.cycles_completed = 0
        self.cycles_faulted = 0
        self.last_fault: str | None = None
        self._stop = threading.Event()
        self._work: Future | None = None
        self._deadline = 0.0
        self._phase = ""
        self._job = None
        self._timing: dict = {}
        self._vision_t0 = 0.0
        self._heartbeat = 0
        self._status_line = ""
        self._fault_logged: str | None = None
        self.state = "idle"

    # ------------------------------------------------------------ start and stop

    def open_devices(self) -> None:
        """Open the journal and the devices (retrying the links), pick the first state."""
        cfg = self.cfg
        self.journal = Journal(cfg.journal_path)
        interrupted = self.journal.recover()
        if cfg.modbus.status.enabled:
            st = cfg.modbus.status
            self.status_server = StatusServer(st.host, st.port, st.device_id)
            self.status_server.start()
        self.camera = devices.open_camera(cfg.camera)
        self.masks = devices.MaskSource(cfg.segmenter)
        deadline = self.clock() + cfg.cell.startup_timeout_s
        self._retry_until(deadline, self.interlocks.connect, "interlocks")
        self._retry_until(deadline, self.mcu.open, "mcu")
        self.cfg.bundle_root.mkdir(parents=True, exist_ok=True)
        for c in interrupted:
            log.warning("cycle_interrupted", cycle=c.cycle_id, had_cut=c.had_cut, last_state=c.last_state)
        first = self._startup_fault(interrupted)
        build_machine(self, initial="fault" if first else "idle")
        if first:
            cycle_id, code, msg = first
            self.mcu.stop()
            self.last_fault = code
            self.journal.fault(cycle_id, "startup", code, msg)
            log.error("fault", code=code, message=msg, cycle=cycle_id)
        self.cycles_completed, self.cycles_faulted = self.journal.counts()
        self._apply_outputs()
        self._publish(force=True)
        self.notifier.ready(self._status_text())
        log.info("cell_ready", state=self.state, cycle_count=self.cycles_completed)

    def _startup_fault(self, interrupted) -> tuple[int | None, str, str] | None:
        cut = [c for c in interrupted if c.had_cut]
        if cut:
            c = cut[-1]
            return c.cycle_id, "unfinished_cycle", (f"cycle {c.cycle_id} was interrupted in {c.last_state} after "
                                                    "cutting began; check the table, then press reset")
        st = self.mcu.status()
        if st is not None and st.state == "fault":
            # An MCU boots latched (power-on, reset, watchdog): only the operator's reset unlocks it.
            return None, f"mcu_fault_{st.fault_code}", f"the MCU is latched in fault {st.fault_code}: press reset"
        return None

    def _retry_until(self, deadline: float, fn: Callable[[], None], what: str) -> None:
        while True:
            try:
                fn()
                return
            except EdgeError as exc:
                if self.clock() >= deadline or self._stop.is_set():
                    raise
                log.warning("device_retry", device=what, code=exc.code, message=exc.message)
                time.sleep(0.5)

    def request_stop(self, *_args) -> None:
        self._stop.set()

    def shutdown(self) -> None:
        """Saw off, outputs safe. A running cycle stays 'running' in the journal, so a
        restart after a stop during a cut starts in fault like after a crash."""
        self.notifier.stopping()
        self.mcu.stop()
        self.interlocks.safe_off()
        self.mcu.close()
        self.interlocks.close()
        close_camera = getattr(self.camera, "close", None)
        if close_camera:
            try:
                close_camera()
            except Exception:  # noqa: BLE001 - at exit
                pass
        if self.status_server:
            self.status_server.stop()
        if self.journal:
            self.journal.close()

    def run(self) -> int:
        period = 1.0 / self.cfg.cell.tick_hz
        wd_every = self.notifier.watchdog_interval_s
        next_wd = self.clock()
        next_tick = self.clock()
        while not self._stop.is_set():
            self.tick()
            now = self.clock()
            if wd_every is not None and now >= next_wd:  # only a loop that ticks pings
                self.notifier.watchdog()
                next_wd = now + wd_every
            next_tick += period
            if next_tick < now - period:  # overran by more than a tick: log, do not try to catch up
                log.warning("tick_overrun", late_ms=round((now - next_tick) * 1000, 1), state=self.state)
                next_tick = now
            self._stop.wait(max(0.0, next_tick - self.clock()))
        return EXIT_OK

    # ------------------------------------------------------------ the tick

    def tick(self) -> None:
        try:
            self._tick()
        except EdgeError as exc:
            self.fault(exc.code, exc.message)
        except Exception as exc:  # noqa: BLE001 - a bug must still stop the saw
            log.exception("internal_error")
            self.fault("internal_error", f"{type(exc).__name__}: {exc}")
        self._publish()

    def _tick(self) -> None:
        try:
            self.io = self.interlocks.poll()
        except EdgeError as exc:
            if self.state != "fault":
                raise
            self._note_in_fault(exc.code, exc.message)
            return self._tick_fault(io_ok=False)  # keep the MCU link pumped; no reset without the I/O
        if self.state == "fault":
            return self._tick_fault(io_ok=True)
        top = top_state(self.state)
        if not self.io.estop_ok:
            raise EdgeError("estop", FAULTS["estop"][1])
        if top in WORKING and not self.io.guard_closed:
            raise EdgeError("guard_open", f"guard opened during {self.state}")
        if top in ("capture", "plan", "cut") and not self.io.fixture_clamped:
            raise EdgeError("fixture_released", f"the fixture released during {self.state}")
        if top == "cut":
            return self._tick_cut()
        if self.mcu.is_open:
            self.mcu.poll(0.0)  # heartbeats, and an MCU reset noticed while idle
        getattr(self, f"_tick_{top}")()

    def _tick_idle(self) -> None:
        if not self.io.start_pressed:
            return
        why = self._not_ready_reason()
        if why:
            log.warning("start_refused", reason=why)
            return
        assert self.journal is not None
        self.cycle_id = self.journal.begin_cycle("fixture_check")
        self.start()  # trigger: idle -> fixture_check

    def _not_ready_reason(self) -> str | None:
        if not self.io.safe:
            return "e-stop or guard not safe"
        if not self.io.push_rod_retracted:
            return "push rod not retracted"
        if not self.mcu.is_open:
            return "motion controller not connected"
        return None

    def _tick_fixture_check(self) -> None:
        if self.io.fixture_clamped and self.io.push_rod_retracted:
            self.clamped()
        elif self.clock() > self._deadline:
            code = "fixture_not_clamped" if not self.io.fixture_clamped else "push_rod_not_retracted"
            raise EdgeError(code, FAULTS[code][1])

    def _tick_capture(self) -> None:
        if self._work_done():
            bundle = self._work.result()
            self.journal.bundle(self.cycle_id, str(bundle.path))
            self._bundle = bundle
            self.captured()

    def _tick_plan(self) -> None:
        if not self._work_done():
            return
        try:
            vision: Vision = self._work.result()
        except EdgeError as exc:
            if getattr(exc, "plan_json", None):
                self.journal.plan(self.cycle_id, exc.plan_json)
            raise
        self._job = vision.job
        self.journal.job(self.cycle_id, vision.job_text, vision.plan_text)  # from here the cut counts as begun
        self.mcu.start_job(vision.job)
        vision.timing_ms["vision_total"] = round((self.clock() - self._vision_t0) * 1000, 2)
        self._timing = vision.timing_ms
        log.info("job_sent", cycle=self.cycle_id, segments=segment_count(vision.job), timing_ms=vision.timing_ms)
        if self.cfg.planner.save_overlay:
            _in_thread(self._write_overlay, vision, self.cycle_id)
        self.planned()  # -> cut_G1

    def _tick_cut(self) -> None:
        st = self.mcu.poll(self.cfg.mcu.poll_s)
        if st.state == "fault":
            raise EdgeError(st.fault_code or "mcu_failed", f"the MCU reported fault {st.fault_code}")
        target = len(CURVES) if st.job_done else (CURVES.index(st.curve) if st.curve in CURVES else 0)
        while self.state.startswith("cut_") and CURVES.index(curve_of(self.state)) < target:
            self.journal.ack(self.cycle_id, curve_of(self.state), st.segments_acked, st.segments_executed)
            if self.state == "cut_G5":
                want = segment_count(self._job)
                if st.segments_executed != want:
                    raise EdgeError("mcu_incomplete", f"job done with {st.segments_executed} of {want} segments executed")
            self.curve_done()

    def _tick_push_out(self) -> None:
        now = self.clock()
        if self._phase == "extend" and self.io.push_rod_extended:
            self._phase, self._deadline = "retract", now + self.cfg.cell.push_out_timeout_s
            self._apply_outputs()
        elif self._phase == "retract" and self.io.push_rod_retracted and not self.io.push_rod_extended:
            self.journal.timing(self.cycle_id, self._timing)
            self.journal.complete(self.cycle_id)
            self.cycles_completed += 1
            log.info("cycle_completed", cycle=self.cycle_id, cycle_count=self.cycles_completed)
            self.cycle_id = None
            self.pushed_out()
        elif now > self._deadline:
            limit = "extended" if self._phase == "extend" else "retracted"
            raise EdgeError("push_rod_timeout", f"the push rod did not reach its {limit} limit in "
                            f"{self.cfg.cell.push_out_timeout_s} s")

    def _tick_fault(self, io_ok: bool) -> None:
        if self.mcu.is_open:
            try:
                self.mcu.poll(0.0)
            except EdgeError as exc:
                self._note_in_fault(exc.code, exc.message)
                self.mcu.close()  # reopened by the operator's reset
        if not io_ok:
            return
        if self.io.start_pressed:
            log.warning("start_ignored", reason="in fault: press reset first", fault=self.last_fault)
        if self.io.reset_pressed:
            self.reset()  # guarded by reset_allowed()

    # ------------------------------------------------------------ machine callbacks

    def reset_allowed(self) -> bool:
        why = None
        if not self.interlocks.connected:
            why = "no connection to the I/O"
        elif not self.io.safe:
            why = "e-stop or guard not safe"
        elif not self.io.push_rod_retracted:
            why = "push rod not retracted"
        else:
            try:
                if not self.mcu.is_open:
                    self.mcu.open()
                self.mcu.clear_fault()
            except EdgeError as exc:
                why = f"motion controller: {exc.code}: {exc.message}"
        if why:
            log.warning("reset_refused", reason=why, fault=self.last_fault)
            return False
        log.info("reset", fault=self.last_fault)
        self.cycle_id = None
        self._fault_logged = None
        return True

    def on_state_change(self) -> None:
        state = self.state
        if self.cycle_id is not None and self.journal is not None and state != "fixture_check":
            self.journal.state(self.cycle_id, state)
        log.info("state", state=state, cycle=self.cycle_id)
        now = self.clock()
        top = top_state(state)
        if top == "fixture_check":
            self._deadline = now + self.cfg.cell.fixture_check_timeout_s
        elif top == "capture":
            self._vision_t0 = now
            self._start_work(self._capture_work, self.cycle_id)
        elif top == "plan":
            self._start_work(self._plan_work, self._bundle, self.cycle_id)
        elif top == "push_out":
            self._phase, self._deadline = "extend", now + self.cfg.cell.push_out_timeout_s
        self._apply_outputs()
        self._publish(force=True)

    def fault(self, code: str, message: str) -> None:
        """Saw off first, then everything else."""
        if self.state == "fault":
            self._note_in_fault(code, message)
            return
        self.mcu.stop()
        self.interlocks.safe_off()
        self._work = None
        self._fault_logged = code
        state = self.state
        self.last_fault = code
        log.error("fault", code=code, message=message, state=state, cycle=self.cycle_id)
        if self.journal is not None:
            self.journal.fault(self.cycle_id, state, code, message)
        if self.cycle_id is not None:
            self.cycles_faulted += 1
        self.fail()

    def _note_in_fault(self, code: str, message: str) -> None:
        if code != self._fault_logged:
            log.warning("while_in_fault", code=code, message=message, fault=self.last_fault)
            self._fault_logged = code

    # ------------------------------------------------------------ vision (worker thread)

    def _start_work(self, fn: Callable, *args) -> None:
        self._deadline = self.clock() + self.cfg.cell.capture_plan_timeout_s
        self._work = _in_thread(fn, *args)

    def _work_done(self) -> bool:
        if self._work is None:
            raise EdgeError("internal_error", f"no work running in {self.state}")
        if not self._work.done():
            if self.clock() > self._deadline:
                raise EdgeError("capture_plan_timeout", f"{self.state} took longer than "
                                f"{self.cfg.cell.capture_plan_timeout_s} s")
            return False
        return True

    def _capture_work(self, cycle_id: int):
        return devices.capture(self.camera, self.cfg.bundle_root / f"cycle_{cycle_id:06d}")

    def _plan_work(self, bundle, cycle_id: int) -> Vision:
        from edge.result import error_to_json, plan_to_json
        t0 = time.perf_counter()
        timing: dict[str, float] = {}
        model = self.masks.model
        try:
            masks = self.masks.masks_for(bundle)
            t1 = time.perf_counter()
            plan = devices.plan(bundle, masks)
            t2 = time.perf_counter()
            job = plan_motion(plan.curves_mm, self.cfg.motion, cycle_id, mcu_limits=self.mcu.limits)
            t3 = time.perf_counter()
        except EdgeError as exc:
            timing["total"] = round((time.perf_counter() - t0) * 1000, 2)
            exc.plan_json = error_to_json(exc, str(bundle.path), timing, model)  # journalled by the main loop
            raise
        timing.update(segment=round((t1 - t0) * 1000, 2), plan=round((t2 - t1) * 1000, 2),
                      motion=round((t3 - t2) * 1000, 2))
        return Vision(bundle, plan, json.dumps(plan_to_json(plan, str(bundle.path), timing, model)),
                      job, json.dumps(job_to_json(job)), timing)

    def _write_overlay(self, vision: Vision, cycle_id: int) -> None:
        from edge.overlay import draw_plan
        img = draw_plan(vision.bundle.color_bgr, vision.plan.pixel)
        path = self.cfg.bundle_root / f"cycle_{cycle_id:06d}_overlay.png"
        tmp = path.with_suffix(".tmp.png")
        cv2.imwrite(str(tmp), img)
        tmp.replace(path)

    # ------------------------------------------------------------ outputs and status

    def _apply_outputs(self) -> None:
        top = top_state(self.state)
        if top == "fault":
            out = OUTPUTS_BY_STATE["fault"]
        elif top == "idle":
            out = OUTPUTS_BY_STATE["idle"]
        else:
            out = OUTPUTS_BY_STATE["working"]
            if top == "push_out" and self._phase == "extend":
                out = Outputs(light_amber=True, cell_busy=True, push_rod_extend=True)
        self.interlocks.set_outputs(out)

    def _status_text(self) -> str:
        text = f"{self.state} cycles={self.cycles_completed}"
        if self.state == "fault":
            text += f" fault={self.last_fault}"
        if self.cycle_id is not None:
            text += f" cycle={self.cycle_id}"
        return text

    def _publish(self, force: bool = False) -> None:
        self._heartbeat = (self._heartbeat + 1) & 0xFFFF
        io = self.io
        bits = sum(int(v) << i for i, v in enumerate((
            io.estop_ok, io.guard_closed, io.fixture_clamped, io.push_rod_retracted, io.push_rod_extended,
            self.interlocks.connected, self.mcu.is_open)))
        curve = curve_of(self.state)
        if self.status_server:
            packml, cell_state, fault_no = line_codes(self.state, self.last_fault, self.cycle_id)
            self.status_server.publish(StatusSnapshot(
                packml_state=packml, cell_state=cell_state,
                curve=CURVES.index(curve) + 1 if curve else 0, cycles_completed=self.cycles_completed,
                cycles_faulted=self.cycles_faulted, fault_number=fault_no,
                heartbeat=self._heartbeat, interlock_bits=bits, cycle_id=self.cycle_id or 0))
        text = self._status_text()
        if force or text != self._status_line:
            self._status_line = text
            self.notifier.status(text)


def run_cell(cfg: CellConfig) -> int:
    cell = Cell(cfg)
    signal.signal(signal.SIGTERM, cell.request_stop)
    signal.signal(signal.SIGINT, cell.request_stop)
    try:
        try:
            cell.open_devices()
        except EdgeError as exc:
            log.error("startup_failed", code=exc.code, message=exc.message)
            return EXIT_STARTUP
        except OSError as exc:
            log.error("startup_failed", code="startup_failed", message=str(exc))
            return EXIT_STARTUP
        return cell.run()
    finally:
        cell.shutdown()
