"""The cell's fault paths driven with fakes (tests/cell/fakes.py): order, deadlines, refusals.

The same paths run end to end against the real devices in test_cell_e2e.py.
"""

from __future__ import annotations

from dataclasses import replace

import pytest

from edge.cell.faults import CellFault
from edge.cell.machine import FAULT_OUT
from edge.cell.startup import startup_fault
from edge.cell.journal import Interrupted

from .fakes import JOB, into_cut, make_cell, plan_result, reset_through, status


def test_no_job_reaches_the_mcu_before_its_commit():
    """The write-ahead rule: after a crash the journal must know of every job the MCU may have run; so while the
    commit waits (the writer's fsync), tick after tick, nothing is sent; a failed commit never sends."""
    for fails in (False, True):
        cell, dev, events, _ = make_cell()
        dev.journal.hold_jobs = True
        dev.interlocks.press("start")
        cell.tick()
        cell.tick()
        dev.vision.finished, dev.vision.result_value = True, type("B", (), {"path": "/b"})()
        cell.tick()
        assert cell.state == "plan"
        plan_result(dev)
        for _ in range(5):
            cell.tick()
        assert cell.state == "plan" and dev.mcu.jobs == [] and "job_sent" not in events
        if fails:
            dev.journal.held[0].set_exception(OSError(28, "No space left on device"))
        else:
            dev.journal.held[0].set_result(None)
        cell.tick()
        if fails:
            assert cell.state == "fault" and dev.mcu.jobs == [] and "job_sent" not in events
        else:
            assert cell.state == "cut_G1" and dev.mcu.jobs == [JOB]


def test_fault_path_order_stop_then_outputs_then_state_then_journal():
    cell, dev, events, _ = make_cell()
    into_cut(cell, dev, events)
    events.clear()
    dev.interlocks.io = dev.interlocks.io.__class__(**{**dev.interlocks.io.__dict__, "estop_ok": False})
    cell.tick()
    assert cell.state == "fault" and cell.last_fault == "estop"
    names = [e if isinstance(e, str) else e[0] + ":" + str(e[1]) for e in events]
    assert names.index("stop") < names.index("outputs_safe") < names.index("published:fault") \
        < names.index("journal:fault")
    assert dev.interlocks.outputs == FAULT_OUT


def test_a_journal_that_raises_in_the_fault_path_cannot_stop_it():
    cell, dev, events, _ = make_cell()
    dev.journal.raise_on_fault = True
    cell.fault("internal_error", "a bug")
    assert cell.state == "fault" and "stop" in events and dev.interlocks.outputs == FAULT_OUT


def test_a_callback_that_raises_still_leaves_the_cell_in_fault(monkeypatch):
    cell, dev, events, _ = make_cell()

    def broken():
        raise RuntimeError("a bug in a callback")
    monkeypatch.setattr(cell, "on_state_change", broken)
    cell.fault("estop", "e-stop")
    assert cell.state == "fault" and events[0] == "stop" and dev.interlocks.outputs == FAULT_OUT


def test_journal_failed_faults_and_refuses_reset_until_it_can_write():
    cell, dev, events, _ = make_cell()
    into_cut(cell, dev, events)
    dev.journal.error = "OperationalError: database or disk is full"
    cell.tick()
    assert cell.state == "fault" and cell.last_fault == "journal_failed" and "stop" in events
    dev.interlocks.press("reset")
    cell.tick()
    assert cell.state == "fault"  # refused while it lasts
    dev.journal.error = None
    dev.interlocks.press("reset")
    cell.tick()
    assert cell.state == "resetting"
    cell.tick()
    assert cell.state == "idle"


def test_start_with_the_journal_failing_is_refused():
    cell, dev, events, _ = make_cell()
    dev.journal.error = "disk full"
    dev.interlocks.press("start")
    cell.tick()
    assert cell.state == "fault" and cell.last_fault == "journal_failed" and cell.cycle_id is None


def test_mcu_idle_before_job_done_is_cut_stalled():
    cell, dev, events, _ = make_cell()
    into_cut(cell, dev, events)
    dev.mcu.st = status("running", job_id=7, curve="G2", executed=4)
    cell.tick()
    assert cell.state == "cut_G2"
    dev.mcu.st = status("idle", job_id=7, executed=5)
    cell.tick()
    assert cell.state == "fault" and cell.last_fault == "cut_stalled"


def test_idle_from_before_the_job_is_not_a_stall():
    cell, dev, events, _ = make_cell()
    into_cut(cell, dev, events)
    dev.mcu.st = status("idle", job_id=6, done=True)  # the previous job's status, ours not begun yet
    cell.tick()
    assert cell.state == "cut_G1"


def test_a_cut_past_its_deadline_is_cut_stalled():
    cell, dev, events, clock = make_cell(cell={"cut_deadline_factor": 1.5, "cut_deadline_margin_s": 5.0})
    into_cut(cell, dev, events)
    dev.mcu.st = status("running", job_id=7, curve="G1")
    planned = cell.job_planned_s
    # each curve 2 x 100 mm at 100 mm/s, and 200 mm back to the next curve's start: 5 x 2 s + 4 x 2 s
    assert planned == pytest.approx(18.0)
    clock.t += 1.5 * planned + 5.0 - 0.1
    cell.tick()
    assert cell.state == "cut_G1"
    clock.t += 0.2
    cell.tick()
    assert cell.state == "fault" and cell.last_fault == "cut_stalled"


def test_disk_low_refuses_a_cycle_and_the_reset():
    cell, dev, events, _ = make_cell()
    dev.volume.free = 10.0
    dev.interlocks.press("start")
    cell.tick()
    assert cell.state == "fault" and cell.last_fault == "disk_low" and cell.cycle_id is None
    dev.interlocks.press("reset")
    cell.tick()
    assert cell.state == "fault"
    dev.volume.free = 1e6
    dev.interlocks.press("reset")
    cell.tick()
    assert cell.state == "resetting"


def test_resetting_has_a_deadline_and_a_failing_step_faults_again():
    cell, dev, events, clock = make_cell(initial="fault")
    dev.mcu.reset_result = False  # the handshake never completes
    dev.interlocks.press("reset")
    cell.tick()
    assert cell.state == "resetting"
    clock.t += cell.cfg.cell.reset_timeout_s + 0.1
    cell.tick()
    assert cell.state == "fault" and cell.last_fault == "reset_timeout"
    dev.mcu.reset_result = CellFault("handshake_failed", "no INFO")
    dev.interlocks.press("reset")
    cell.tick()
    cell.tick()
    assert cell.state == "fault" and cell.last_fault == "handshake_failed"


def test_estop_during_resetting_faults():
    cell, dev, events, _ = make_cell(initial="fault")
    dev.mcu.reset_result = False
    dev.interlocks.press("reset")
    cell.tick()
    dev.interlocks.io = dev.interlocks.io.__class__(**{**dev.interlocks.io.__dict__, "guard_closed": False})
    cell.tick()
    assert cell.state == "fault" and cell.last_fault == "guard_open"


def test_io_lost_in_fault_keeps_it_in_fault_without_reset():
    """A reset press seen before the I/O was lost must not start a reset once the other reason to refuse it
    (here a failing journal) is gone: without the I/O nobody can see the interlocks the reset needs."""
    from edge.cell.interlocks import InterlockError
    cell, dev, events, _ = make_cell(initial="fault")
    dev.journal.error = "journal_failed"
    dev.interlocks.press("reset")
    cell.tick()  # seen, and refused: the journal is failing
    assert cell.state == "fault"
    dev.interlocks.error = InterlockError("modbus_lost", "gone")
    dev.journal.error = None
    for _ in range(3):
        cell.tick()
        assert cell.state == "fault"


@pytest.mark.parametrize("st, cut_jobs, code", [
    (status("running", job_id=3), set(), "mcu_running"),
    (status("running", job_id=3), {3}, "mcu_running"),   # running a finished cycle's job: still unexplained
    (status("stopped", job_id=3), set(), "mcu_running"),  # stopped by our STOP at open, mid-job
    (status("stopped", job_id=3), {3}, None),             # our own STOP after a fault
    (status("fault", job_id=3, fault="session"), set(), "mcu_running"),
    (status("idle", job_id=3, done=True), set(), None),
    (status("fault", fault="reset"), set(), "mcu_fault_reset"),
])
def test_startup_fault_from_the_mcu(st, cut_jobs, code):
    got = startup_fault([], st, cut_jobs, None)
    assert (got[1] if got else None) == code


def test_startup_fault_order():
    unfinished = [Interrupted(4, True, "cut_G2")]
    assert startup_fault(unfinished, status("running", job_id=4), {4}, "low")[1] == "unfinished_cycle"
    assert startup_fault([Interrupted(4, False, "capture")], status(), set(), "low")[1] == "disk_low"
    assert startup_fault([Interrupted(4, False, "capture")], status(), set(), None) is None


def unreset(code, cycle_id=None, state="cut_G2", message="m"):
    return {"t": 1.0, "cycle_id": cycle_id, "state": state, "code": code, "message": message}


def test_a_fault_no_reset_followed_is_where_the_daemon_starts():
    got = startup_fault([], status("stopped", job_id=3), {3}, None, unreset("guard_open", 3))
    assert got[:2] == (3, "unreset_fault") and "guard_open" in got[2] and "cycle 3" in got[2]
    # before the MCU's latch (a power loss in fault latches it too) and the disk; after a cut left unfinished
    assert startup_fault([], status("fault", fault="reset"), set(), "low", unreset("estop"))[1] == "unreset_fault"
    assert startup_fault([Interrupted(4, True, "cut_G2")], status(), {4}, None, unreset("estop"))[1] == "unfinished_cycle"
    # restarted again before a reset: still the first fault's words
    again = startup_fault([], status(), set(), None, unreset("unreset_fault", 3, "startup", got[2]))
    assert again == (3, "unreset_fault", got[2])
    # the MCU's boot latch, never reset: left to the MCU, which reports it while it lasts
    boot = unreset("mcu_fault_reset", None, "startup")
    assert startup_fault([], status("fault", fault="reset"), set(), None, boot)[1] == "mcu_fault_reset"
    assert startup_fault([], status(), set(), None, boot) is None
    assert startup_fault([], status(), set(), None, None) is None


def test_the_operator_reset_is_journalled_when_it_completes():
    cell, dev, events, _ = make_cell(initial="fault")
    cell.last_fault = "guard_open"
    dev.mcu.reset_result = False
    dev.interlocks.press("reset")
    cell.tick()
    assert cell.state == "resetting" and ("journal", "reset", "guard_open") not in events
    dev.mcu.reset_result = True
    cell.tick()
    assert cell.state == "idle" and ("journal", "reset", "guard_open") in events


def test_outputs_that_raise_do_not_keep_the_saw_running():
    cell, dev, events, _ = make_cell()

    def broken():
        raise RuntimeError("pymodbus internals")
    dev.interlocks.safe_off = broken
    cell.fault("estop", "e-stop")
    assert events[0] == "stop" and cell.state == "fault"


def _line(cell) -> tuple[int, int, int]:
    from edge.cell.status_server import line_codes

    return line_codes(cell.state, cell.last_fault, cell.boot_latch, cell.fault_before)


def test_the_line_reads_no_fault_after_the_first_reset_of_the_boot_latch():
    cell, dev, events, _ = make_cell(initial="fault")
    cell.fault_at_start(None, "mcu_fault_reset", "MCU latched reset: press reset")
    assert _line(cell)[1:] == (8, 0)  # awaiting the first reset
    dev.interlocks.press("reset")
    cell.tick()
    assert cell.state == "resetting" and _line(cell)[1:] == (10, 0)  # the reset itself: no fault either
    cell.tick()
    assert cell.state == "idle"
    assert _line(cell)[2] == 0  # before: 60, a fault that never was
    # a real fault is still read after its reset, and a later boot latch does not hide it
    cell.fault("guard_open", "guard opened")
    reset_through(cell, dev)
    cell.fault("mcu_fault_reset", "the MCU rebooted")
    assert _line(cell)[1:] == (8, 2)
    reset_through(cell, dev)
    assert cell.state == "idle" and _line(cell)[2] == 2


def test_the_mcu_found_latched_at_a_cycles_start_is_still_read_after_the_reset():
    cell, dev, events, _ = make_cell(initial="idle")
    cell.cycle_id = 12
    cell.fault("mcu_fault_reset", "the MCU was latched as the cycle started")
    reset_through(cell, dev)
    assert cell.state == "idle" and _line(cell)[2] == 60


def test_the_plan_starts_from_where_the_gantry_stands():
    cell, dev, events, _ = make_cell()
    dev.mcu.st = dev.mcu.st.__class__(**{**dev.mcu.st.__dict__, "position_mm": (1500.0, 900.0, 5.0)})
    dev.interlocks.press("start")
    cell.tick()
    cell.tick()
    dev.vision.finished, dev.vision.result_value = True, type("B", (), {"path": "/b"})()
    cell.tick()
    assert cell.state == "plan" and dev.vision.start_mm == (1500.0, 900.0, 5.0)  # before: none, a blind first move


class _Snapshots:
    """The status server's side of StatusPublisher: every snapshot it is handed."""

    def __init__(self):
        self.got = []

    def publish(self, snapshot):
        self.got.append(snapshot)


def _published_cell(initial="idle"):
    from edge.cell.status import StatusPublisher

    cell, dev, events, clock = make_cell(initial=initial)
    server = _Snapshots()
    cell.dev.status = StatusPublisher(server, type("N", (), {"status": lambda self, text: None})())
    return cell, dev, server


def test_the_status_heartbeat_counts_ticks_not_publishes():
    cell, dev, server = _published_cell()
    cell.tick()
    dev.interlocks.press("start")  # idle -> fixture_check: a state change publishes at once too
    cell.tick()
    assert cell.state == "fixture_check"
    cell.tick()
    beats = [s.heartbeat for s in server.got]
    assert max(beats) == 3, beats  # before: 4 (+2 on the tick that changed the state)


def test_the_status_map_shows_no_safe_interlock_from_a_lost_link():
    from edge.cell.interlocks import InterlockError

    cell, dev, server = _published_cell()
    cell.tick()
    assert server.got[-1].interlock_bits & 0b11 == 0b11  # e-stop ok, guard closed: read just now
    dev.interlocks.error = InterlockError("modbus_lost", "the I/O is gone")
    cell.tick()  # faults modbus_lost
    cell.tick()  # in fault, the I/O still unreadable
    assert cell.state == "fault" and not cell.io_ok
    assert server.got[-1].interlock_bits & 0b11111 == 0, bin(server.got[-1].interlock_bits)


def test_the_status_map_carries_the_cells_counts_cycle_and_links():
    """Registers 3-5 and 9-10 and interlock bits 5-6 as the cell has them (before, the cycle id, the faulted
    count and the MCU-connected bit could each have read anything and every test passed)."""
    from edge.cell.status import status_text

    cell, dev, server = _published_cell()
    cell.cycles_completed, cell.cycles_faulted = 12, 3
    cell.next_cycle_id = 70005
    cell.tick()
    dev.interlocks.press("start")
    cell.tick()
    snap = server.got[-1]
    assert cell.state == "fixture_check" and cell.cycle_id == 70005
    assert (snap.cycle_id, snap.cycles_completed, snap.cycles_faulted) == (70005, 12, 3)
    assert snap.interlock_bits >> 5 & 0b11 == 0b11  # I/O connected, MCU connected
    dev.mcu.is_open = False
    dev.interlocks.io = replace(dev.interlocks.io, guard_closed=False)
    cell.tick()
    snap = server.got[-1]
    assert cell.state == "fault" and snap.cycles_faulted == 4 and snap.interlock_bits >> 6 & 1 == 0
    cell.state = "resetting"  # the STATUS= line names the fault while the reset runs, too
    assert "fault=guard_open" in status_text(cell)


def into_state(cell, dev, events, where):
    dev.interlocks.press("start")
    cell.tick()
    if where in ("capture", "plan"):
        cell.tick()
    if where == "plan":
        dev.vision.finished, dev.vision.result_value = True, type("B", (), {"path": "/b"})()
        cell.tick()
        dev.vision.finished = False
    assert cell.state == where


LOST = {"estop_ok": ("estop", {}), "guard_closed": ("guard_open", {}), "fixture_clamped": ("fixture_released", {}),
        "push_rod_retracted": ("push_rod_moved", {"push_rod_extended": True})}


@pytest.mark.parametrize("where, need", [("fixture_check", n) for n in ("estop_ok", "guard_closed")] +
                         [(w, n) for w in ("capture", "plan", "cut_G1") for n in LOST])
def test_a_need_lost_during_the_cycle_stops_it_at_once(where, need):
    """Each need of each working state, lost, is its own fault in the same tick, the saw stopped (the state
    table's needs are the rule; this checks them against SAFETY.md's list, not against themselves). The push
    rod shares the table with the saw: before, only the fixture check looked at it."""
    cell, dev, events, _ = make_cell()
    if where == "cut_G1":
        into_cut(cell, dev, events)
    else:
        into_state(cell, dev, events, where)
    events.clear()
    code, also = LOST[need]
    dev.interlocks.io = replace(dev.interlocks.io, **{need: False, **also})
    cell.tick()
    assert cell.state == "fault" and cell.last_fault == code
    assert "stop" in events  # the saw stopped at once


def test_capture_and_plan_share_one_budget():
    cell, dev, events, clock = make_cell(cell={"capture_plan_timeout_s": 20.0})
    dev.interlocks.press("start")
    cell.tick()
    cell.tick()
    assert cell.state == "capture"
    dev.vision.finished = False
    clock.t += 18.0
    cell.tick()
    assert cell.state == "capture"
    dev.vision.finished, dev.vision.result_value = True, type("B", (), {"path": "/b"})()
    cell.tick()
    assert cell.state == "plan"
    dev.vision.finished = False
    clock.t += 3.0  # 21 s since the capture began (before: plan had 20 s of its own)
    cell.tick()
    assert cell.state == "fault" and cell.last_fault == "capture_plan_timeout"


def test_an_mcu_that_loses_the_job_it_took_stops_the_cut_at_once():
    """It ACKed our segments, then reports no job (or another): not a cut in progress until the deadline."""
    cell, dev, events, _ = make_cell()
    into_cut(cell, dev, events)
    st = dev.mcu.st.__dict__
    # a status older than the ACKs (the one announcing the job lost on the line) says nothing of the job yet
    dev.mcu.st = dev.mcu.st.__class__(**{**st, "state": "idle", "job_id": 0, "segments_acked": 12})
    cell.tick()
    assert cell.state == "cut_G1"
    dev.mcu.st = dev.mcu.st.__class__(**{**st, "state": "idle", "job_id": 0, "segments_acked": 12,
                                         "segments_acked_in_status": 12})
    cell.tick()
    assert cell.state == "fault" and cell.last_fault == "cut_stalled"  # before: cut_G1 until cut_stalled by the clock


def test_a_completed_cycle_has_the_journal_drop_old_cycles_json(tmp_path):
    cell, dev, events, _ = make_cell(journal={"keep_cycles": 7}, cell={"state_dir": str(tmp_path)})
    cell.cycle_id, cell.timing = 3, {}
    cell.complete_cycle()
    journal = [e for e in events if e[0] == "journal"]
    assert journal[-2:] == [("journal", "complete", 3), ("journal", "forget_old_json", 7)]


def test_a_faulted_cycle_has_the_journal_drop_old_cycles_json_too(tmp_path):
    """A cell that only ever faults still keeps no more than journal.keep_cycles cycles' JSON."""
    cell, dev, events, _ = make_cell(journal={"keep_cycles": 5}, cell={"state_dir": str(tmp_path)})
    into_cut(cell, dev, events)
    dev.interlocks.io = replace(dev.interlocks.io, guard_closed=False)
    cell.tick()
    assert cell.state == "fault"
    journal = [e[1:] for e in events if e[0] == "journal"]
    assert ("forget_old_json", 5) in journal[journal.index(next(e for e in journal if e[0] == "fault")):]


@pytest.mark.parametrize("err, code", [(OSError(28, "No space left on device"), "disk_low"),
                                       (OSError(5, "Input/output error"), "camera_failed"),
                                       (RuntimeError("usb reset"), "camera_failed")])
def test_a_capture_the_disk_has_no_room_for_is_disk_low_not_the_camera(tmp_path, err, code):
    from edge.cell import devices
    from edge.errors import EdgeError

    class Camera:
        def capture(self, bundle_dir):
            raise err

    with pytest.raises(EdgeError) as e:
        devices.capture(Camera(), tmp_path / "cycle_000001")
    assert e.value.code == code


def test_a_real_camera_whose_bundle_the_disk_has_no_room_for_is_disk_low(tmp_path, monkeypatch):
    """The synthetic camera writes through finish_capture, as the Kinect and replay cameras do."""
    import errno

    from edge.camera import base
    from edge.camera.factory import open_camera
    from edge.cell import devices
    from edge.errors import EdgeError
    from tests.camera.scenes import scene_fn

    def full_disk(bundle, folder):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(base, "write_bundle", full_disk)
    with open_camera("synthetic", seed=40, n_frames=2, min_valid=1, size=(1280, 720), scene_fn=scene_fn) as cam:
        with pytest.raises(EdgeError) as e:
            devices.capture(cam, tmp_path / "cycle_000001")
    assert e.value.code == "disk_low"  # before: bundle_write_failed, a camera fault


def test_a_start_waits_for_the_journal_to_take_the_last_cycles_writes():
    cell, dev, events, _ = make_cell()
    dev.journal.lag = "a journal write has waited 0.3 s"
    dev.interlocks.press("start")
    cell.tick()
    assert cell.state == "idle"  # refused, nothing begun
    assert not [e for e in events if e[:2] == ("journal", "begin")]
    dev.journal.lag = None
    dev.interlocks.press("start")
    cell.tick()
    assert cell.state == "fixture_check"
