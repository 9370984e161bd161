"""What each state does: the ``on_enter`` / ``on_tick`` / ``on_deadline`` columns of machine.STATES.

Functions of the cell (edge/cell/cell.py), short, never waiting: a tick
reads what the interlocks, the MCU link and the vision worker already have,
decides, and returns. A step that finds something wrong raises ``CellFault``
(or lets a device's ``EdgeError`` through); the cell's one fault path does
the rest.
"""

from __future__ import annotations

from .faults import CellFault
from .interlocks import Outputs
from .jobtypes import segment_count
from .motion import planned_duration_s
from .names import CURVES, curve_of


def no_deadline(cell) -> Exception:
    return CellFault("internal_error", f"deadline in {cell.state}, which has none")


# ------------------------------------------------------------ idle and fixture_check

IDLE_READY_OUT = Outputs(light_green=True, cell_ready=True)
IDLE_WAITING_OUT = Outputs(light_amber=True)  # a start would be refused: the light says so, not ready


def enter_idle(cell) -> None:
    # A start pressed while the cell was resetting or pushing out (its debounce ending in idle) would start
    # a cycle the operator never saw the green light for.
    cell.interlocks.forget_press("start")


def idle_outputs(cell) -> Outputs:
    return IDLE_READY_OUT if cell.not_ready_reason() is None else IDLE_WAITING_OUT


def tick_idle(cell) -> None:
    if not cell.io.start_pressed:
        return
    why = cell.not_ready_reason()
    if why:
        cell.log.warning("start_refused", reason=why)
        return
    if cell.volume_low():
        raise CellFault("disk_low", cell.volume_text())
    cell.begin_cycle()
    cell.start()  # -> fixture_check


def tick_fixture_check(cell) -> None:
    if cell.io.fixture_clamped and cell.io.push_rod_retracted:
        cell.clamped()


def fixture_check_expired(cell) -> Exception:
    return CellFault("fixture_not_clamped" if not cell.io.fixture_clamped else "push_rod_not_retracted")


# ------------------------------------------------------------ capture and plan (the vision worker)

def enter_capture(cell) -> None:
    cell.vision_t0 = cell.clock()
    cell.vision.start_capture(cell.cycle_id)


def tick_capture(cell) -> None:
    if not cell.vision.done():
        return
    bundle = cell.vision.result()
    cell.journal.bundle(cell.cycle_id, str(bundle.path))
    cell.bundle = bundle
    cell.captured()


def plan_deadline_s(cell) -> float:
    """What is left of capture_plan_timeout_s: the budget is for capture and plan together."""
    return cell.cfg.cell.capture_plan_timeout_s - (cell.clock() - cell.vision_t0)


def enter_plan(cell) -> None:
    st = cell.mcu_status  # at rest here: the gantry's position now is where the job starts
    cell.vision.start_plan(cell.bundle, cell.cycle_id, cell.mcu.limits, cell.mcu.prepare,
                           None if st is None else tuple(st.position_mm))
    cell.job_commit = None


def tick_plan(cell) -> None:
    """Two steps: the plan's job is committed to the journal (write-ahead), then handed to the MCU."""
    if cell.job_commit is None:
        if not cell.vision.done():
            return
        try:
            vision = cell.vision.result()
        except Exception as exc:
            plan_json = getattr(exc, "plan_json", None)
            if plan_json:
                cell.journal.plan(cell.cycle_id, plan_json)
            overlay = getattr(exc, "overlay", None)
            if overlay is not None and cell.cfg.planner.save_overlay:
                cell.vision.write_overlay(overlay, cell.cycle_id)
            raise
        cell.vision_result = vision
        cell.job_commit = cell.journal.job(cell.cycle_id, vision.job_text, vision.plan_text)
        return
    if not cell.job_commit.done():
        return
    cell.job_commit.result()  # a failed commit raises: the job is never sent
    vision = cell.vision_result
    cell.job = vision.job
    cell.job_planned_s = planned_duration_s(vision.job, cell.mcu.axis_speeds_mm_s)
    cell.mcu.start_job(vision.prepared)  # checked and encoded by the worker; streamed from the next polls
    vision.timing_ms["vision_total"] = round((cell.clock() - cell.vision_t0) * 1000, 2)
    cell.timing = vision.timing_ms
    cell.log.info("job_sent", cycle=cell.cycle_id, segments=segment_count(vision.job),
                  planned_s=round(cell.job_planned_s, 1), timing_ms=vision.timing_ms)
    if cell.cfg.planner.save_overlay:
        cell.vision.write_overlay(vision.overlay, cell.cycle_id)
    cell.planned()  # -> cut_G1


def vision_expired(cell) -> Exception:
    return CellFault("capture_plan_timeout", f"{cell.state} took longer than {cell.cfg.cell.capture_plan_timeout_s} s")


# ------------------------------------------------------------ cut_G1 .. cut_G5

def cut_deadline_s(cell) -> float:
    c = cell.cfg.cell
    return c.cut_deadline_factor * cell.job_planned_s + c.cut_deadline_margin_s


def tick_cut(cell) -> None:
    st = cell.mcu_status
    if st is None:
        return
    if st.state == "fault":
        raise CellFault(f"mcu_fault_{st.fault_code}" if st.fault_code else "mcu_failed",
                        f"the MCU reported fault {st.fault_code}")
    ours = st.job_id == cell.job.job_id
    if not ours and st.segments_acked_in_status > 0:  # it took our segments, so it had our job: now none, or another
        raise CellFault("cut_stalled", f"the MCU reports job {st.job_id or 'none'} ({st.state}) in {cell.state}, "
                        f"after taking {st.segments_acked} segments of job {cell.job.job_id}")
    done = ours and st.job_done
    if ours and st.state in ("idle", "stopped") and not done:
        raise CellFault("cut_stalled", f"the MCU reports {st.state} in {cell.state} before the job was done "
                        f"({st.segments_executed} of {segment_count(cell.job)} segments executed)")
    target = len(CURVES) if done else (CURVES.index(st.curve) if ours and st.curve in CURVES else 0)
    while cell.state.startswith("cut_") and CURVES.index(curve_of(cell.state)) < target:
        cell.journal.ack(cell.cycle_id, curve_of(cell.state), st.segments_acked, st.segments_executed)
        if cell.state == "cut_G5":
            want = segment_count(cell.job)
            if st.segments_executed != want:
                raise CellFault("mcu_incomplete", f"job done with {st.segments_executed} of {want} segments executed")
        cell.curve_done()


def cut_expired(cell) -> Exception:
    return CellFault("cut_stalled", f"the job ran past {cut_deadline_s(cell):.1f} s "
                     f"({cell.cfg.cell.cut_deadline_factor} x its planned {cell.job_planned_s:.1f} s "
                     f"+ {cell.cfg.cell.cut_deadline_margin_s} s) in {cell.state}")


# ------------------------------------------------------------ push_out

def enter_push_out(cell) -> None:
    cell.phase = "extend"


def push_out_outputs(cell) -> Outputs:
    return Outputs(light_amber=True, cell_busy=True, push_rod_extend=cell.phase == "extend")


def tick_push_out(cell) -> None:
    io = cell.io
    if cell.phase == "extend" and io.push_rod_extended:
        cell.phase = "retract"
        cell.restart_deadline()
    elif cell.phase == "retract" and io.push_rod_retracted and not io.push_rod_extended:
        cell.complete_cycle()
        cell.pushed_out()  # -> idle


def push_out_expired(cell) -> Exception:
    limit = "extended" if cell.phase == "extend" else "retracted"
    return CellFault("push_rod_timeout", f"the push rod did not reach its {limit} limit in "
                     f"{cell.cfg.cell.push_out_timeout_s} s")


# ------------------------------------------------------------ fault and resetting

def tick_fault(cell) -> None:
    if not cell.io_ok:
        return  # no reset without the I/O
    if cell.io.start_pressed:
        cell.log.warning("start_ignored", reason="in fault: press reset first", fault=cell.last_fault)
    if cell.io.reset_pressed:
        cell.reset()  # guarded by reset_allowed(): -> resetting


def enter_resetting(cell) -> None:
    cell.mcu.begin_reset()


def tick_resetting(cell) -> None:
    if cell.mcu.reset_step():
        cell.log.info("reset_done", fault=cell.last_fault)
        cell.journal.reset(cell.last_fault)  # queued behind every fault it clears
        if cell.boot_latch:  # no fault: the line goes on reading the one before it (0 at boot)
            cell.last_fault, cell.boot_latch = cell.fault_before, False
        cell.reset_done()  # -> idle


def reset_expired(cell) -> Exception:
    return CellFault("reset_timeout", f"the motion controller did not finish its reset "
                     f"({cell.mcu.reset_phase}) within {cell.cfg.cell.reset_timeout_s} s")
