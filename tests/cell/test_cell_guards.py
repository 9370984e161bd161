"""Each guard of the cell's steps, one by one: what must refuse, fault or wait does (tests/cell/fakes.py).

The end-to-end tests reach most of these through the real devices, but not each guard alone: these
are the fast tests that fail when one condition of a start, a reset, a cut or the push-out is lost.
"""

from __future__ import annotations

from dataclasses import replace

import pytest

from edge.cell.faults import BOOT_LATCH
from edge.cell.interlocks import InputFilter, Outputs
from edge.cell.mcu import McuFault
from edge.cell.startup import startup_fault

from .fakes import JOB, into_cut, make_cell, reset_through, status

SEGMENTS = sum(len(c.segments) for c in JOB.curves)


def journal_writes(events, kind: str) -> list[tuple]:
    return [e[2:] for e in events if isinstance(e, tuple) and e[0] == "journal" and e[1] == kind]


# ------------------------------------------------------------ a start

@pytest.mark.parametrize("why", ["guard_open", "push_rod_out", "mcu_closed"])
def test_a_start_the_cell_is_not_ready_for_is_refused_and_nothing_begins(why):
    cell, dev, events, _ = make_cell()
    cell.tick()
    assert dev.interlocks.outputs == Outputs(light_green=True, cell_ready=True)
    if why == "guard_open":
        dev.interlocks.set(guard_closed=False)
    elif why == "push_rod_out":
        dev.interlocks.set(push_rod_retracted=False)
    else:
        dev.mcu.is_open = False
    dev.interlocks.press("start")
    cell.tick()
    assert cell.state == "idle" and cell.cycle_id is None
    assert journal_writes(events, "begin") == [] and not [e for e in events if e[0] == "capture"]
    # the light and the line's cell_ready say what the start found: not ready
    assert dev.interlocks.outputs == Outputs(light_amber=True)


class FilteredInterlocks:
    """The fake's readings through the real debounce and edge filter, one poll per tick."""

    def __init__(self, fake, clock):
        self.fake, self.clock = fake, clock
        self.raw = dict(start=False, reset=False, estop_ok=True, guard_closed=True, fixture_clamped=True,
                        push_rod_retracted=True, push_rod_extended=False)
        self.filter = InputFilter(0.03)

    def poll(self):
        return self.filter.update(dict(self.raw), self.clock.t)

    def forget_press(self, button):
        self.filter.forget_press(button)

    def __getattr__(self, name):  # outputs, safe_off: the fake's
        return getattr(self.fake, name)


@pytest.mark.parametrize("ticks_pressed_while_resetting", [0, 1])
def test_a_start_pressed_before_the_cell_was_idle_starts_nothing(ticks_pressed_while_resetting):
    """Pressed while resetting, its debounce ending in idle: no cycle until it is released and pressed."""
    cell, dev, events, clock = make_cell(initial="fault")
    io = dev.interlocks = cell.interlocks = FilteredInterlocks(dev.interlocks, clock)

    def tick(n=1):
        for _ in range(n):
            clock.t += 0.02
            cell.tick()

    tick()
    dev.mcu.reset_result = False  # the MCU's reset takes a while
    io.raw["reset"] = True
    tick(3)
    io.raw["reset"] = False
    assert cell.state == "resetting"
    io.raw["start"] = True
    tick(ticks_pressed_while_resetting)
    dev.mcu.reset_result = True
    tick(1)
    assert cell.state == "idle"
    tick(5)  # the press's debounce ends in idle
    assert cell.state == "idle" and cell.cycle_id is None
    io.raw["start"] = False
    tick(3)
    io.raw["start"] = True
    tick(3)
    assert cell.state != "idle" and cell.cycle_id is not None  # a press made in idle starts the cycle


def test_cycle_ids_go_up_by_one_per_cycle():
    cell, dev, events, _ = make_cell()
    ids = []
    for _ in range(2):
        dev.interlocks.press("start")
        cell.tick()
        assert cell.state == "fixture_check"
        ids.append(cell.cycle_id)
        cell.fault("guard_open", "guard opened")
        reset_through(cell, dev)
    assert ids[1] == ids[0] + 1 and [r[0] for r in journal_writes(events, "begin")] == ids


# ------------------------------------------------------------ fixture check

def test_the_fixture_check_waits_for_the_push_rod_as_well_as_the_clamp():
    cell, dev, events, clock = make_cell()
    dev.interlocks.press("start")
    cell.tick()
    assert cell.state == "fixture_check"
    dev.interlocks.set(push_rod_retracted=False)
    cell.tick()
    assert cell.state == "fixture_check" and not [e for e in events if e[0] == "capture"]


@pytest.mark.parametrize("clamped, retracted, code", [(False, True, "fixture_not_clamped"),
                                                      (True, False, "push_rod_not_retracted"),
                                                      (False, False, "fixture_not_clamped")])
def test_a_fixture_check_past_its_deadline_names_what_was_missing(clamped, retracted, code):
    cell, dev, events, clock = make_cell()
    dev.interlocks.press("start")
    cell.tick()
    assert cell.state == "fixture_check"
    # fixture_check needs only the e-stop and the guard: the clamp and the rod are what it waits for
    dev.interlocks.set(fixture_clamped=clamped, push_rod_retracted=retracted)
    clock.t += cell.cfg.cell.fixture_check_timeout_s + 0.1
    cell.tick()
    assert cell.state == "fault" and cell.last_fault == code


# ------------------------------------------------------------ the cut

def test_an_mcu_status_in_fault_during_the_cut_faults_at_once_under_its_code():
    cell, dev, events, _ = make_cell()
    into_cut(cell, dev, events)
    events.clear()
    dev.mcu.st = status("fault", job_id=7, curve="G2", fault="limit")
    cell.tick()
    assert cell.state == "fault" and cell.last_fault == "mcu_fault_limit" and events[0] == "stop"


@pytest.mark.parametrize("unsafe", [{"guard_closed": False}, {"estop_ok": False}, {"fixture_clamped": False}])
def test_the_tick_that_reads_an_interlock_no_sends_no_more_of_the_job(unsafe):
    """The link streams the job's segments when it is polled: the needs are judged before that."""
    cell, dev, events, _ = make_cell()
    into_cut(cell, dev, events)
    polls = dev.mcu.polls
    cell.tick()
    assert dev.mcu.polls == polls + 1  # a tick in the cut pumps the link
    events.clear()
    dev.interlocks.set(**unsafe)
    cell.tick()
    assert cell.state == "fault" and events[0] == "stop" and dev.mcu.polls == polls + 1


@pytest.mark.parametrize("state", ["idle", "stopped"])
def test_an_mcu_at_rest_before_the_job_is_done_is_cut_stalled(state):
    cell, dev, events, _ = make_cell()
    into_cut(cell, dev, events)
    dev.mcu.st = status("running", job_id=7, curve="G2", executed=4)
    cell.tick()
    assert cell.state == "cut_G2"
    dev.mcu.st = status(state, job_id=7, curve="G2", executed=5)
    cell.tick()
    assert cell.state == "fault" and cell.last_fault == "cut_stalled" and "stop" in events


@pytest.mark.parametrize("acked", [1, 12])
def test_an_mcu_that_took_even_one_segment_and_then_lost_the_job_is_cut_stalled(acked):
    cell, dev, events, _ = make_cell()
    into_cut(cell, dev, events)
    dev.mcu.st = replace(status("idle", job_id=0), segments_acked=acked, segments_acked_in_status=acked)
    cell.tick()
    assert cell.state == "fault" and cell.last_fault == "cut_stalled"


def test_a_job_done_with_segments_unexecuted_is_mcu_incomplete_not_a_good_cycle():
    cell, dev, events, _ = make_cell()
    into_cut(cell, dev, events)
    dev.mcu.st = status("idle", job_id=7, done=True, executed=3)
    cell.tick()
    assert cell.state == "fault" and cell.last_fault == "mcu_incomplete" and cell.cycles_completed == 0


def test_each_curve_is_acknowledged_in_the_journal_as_the_mcu_passes_it():
    cell, dev, events, _ = make_cell()
    into_cut(cell, dev, events)
    assert journal_writes(events, "bundle") == [(cell.cycle_id,)]
    dev.mcu.st = status("running", job_id=7, curve="G3", executed=6)
    cell.tick()
    assert cell.state == "cut_G3" and journal_writes(events, "ack") == [(cell.cycle_id, "G1"), (cell.cycle_id, "G2")]
    dev.mcu.st = status("idle", job_id=7, done=True, executed=SEGMENTS)
    cell.tick()
    assert cell.state == "push_out"
    assert [r[1] for r in journal_writes(events, "ack")] == ["G1", "G2", "G3", "G4", "G5"]
    assert [r[1] for r in journal_writes(events, "state")][-4:] == ["cut_G3", "cut_G4", "cut_G5", "push_out"]


# ------------------------------------------------------------ push-out

def test_the_push_out_completes_only_once_the_rod_has_left_its_extended_switch():
    cell, dev, events, _ = make_cell()
    into_cut(cell, dev, events)
    dev.mcu.st = status("idle", job_id=7, done=True, executed=SEGMENTS)
    cell.tick()
    assert cell.state == "push_out" and dev.interlocks.outputs.push_rod_extend
    dev.interlocks.set(push_rod_retracted=False, push_rod_extended=True)
    cell.tick()
    assert cell.phase == "retract" and not dev.interlocks.outputs.push_rod_extend
    dev.interlocks.set(push_rod_retracted=True, push_rod_extended=True)  # both switches on: a wiring fault, not home
    cell.tick()
    assert cell.state == "push_out" and cell.cycles_completed == 0
    dev.interlocks.set(push_rod_extended=False)
    cell.tick()
    assert cell.state == "idle" and cell.cycles_completed == 1


# ------------------------------------------------------------ fault and reset

@pytest.mark.parametrize("unsafe", [{"estop_ok": False}, {"guard_closed": False}, {"push_rod_retracted": False}])
def test_a_reset_the_interlocks_refuse_leaves_the_cell_in_fault_and_the_mcu_alone(unsafe):
    cell, dev, events, _ = make_cell()
    into_cut(cell, dev, events)
    cell.fault("guard_open", "guard opened")
    dev.interlocks.set(**unsafe)
    dev.interlocks.press("reset")
    cell.tick()
    assert cell.state == "fault" and dev.mcu.reset_phase == ""  # the MCU's reset never begun
    dev.interlocks.set(estop_ok=True, guard_closed=True, push_rod_retracted=True)
    reset_through(cell, dev)
    assert cell.state == "idle"


def test_a_reset_ends_the_faulted_cycle_so_later_states_are_not_journalled_into_it():
    cell, dev, events, _ = make_cell()
    into_cut(cell, dev, events)
    faulted = cell.cycle_id
    cell.fault("guard_open", "guard opened")
    reset_through(cell, dev)
    assert cell.state == "idle" and cell.cycle_id is None
    assert [r[1] for r in journal_writes(events, "state") if r[0] == faulted][-1] == "fault"


def test_the_boot_latchs_reset_leaves_no_fault_standing():
    cell, dev, events, _ = make_cell(initial="fault")
    cell.fault_at_start(None, BOOT_LATCH, "MCU latched reset: press reset")
    reset_through(cell, dev)
    assert cell.state == "idle" and cell.last_fault is None and not cell.boot_latch


def test_an_mcu_link_that_fails_in_fault_is_closed_for_the_reset_to_reopen():
    cell, dev, events, _ = make_cell()
    cell.fault("guard_open", "guard opened")

    def lost(timeout_s):
        raise McuFault("link_lost", "the serial port went away")
    dev.mcu.poll = lost
    cell.tick()
    assert cell.state == "fault" and not dev.mcu.is_open


def test_a_fault_the_daemon_starts_in_is_journalled_unless_recovery_did():
    for journalled, rows in ((False, 1), (True, 0)):
        cell, dev, events, _ = make_cell(initial="fault")
        cell.fault_at_start(None, "mcu_running", "found running", journalled=journalled)
        assert len(journal_writes(events, "fault")) == rows and cell.last_fault == "mcu_running"


def test_the_mcus_boot_latch_inside_a_cycle_is_an_unreset_fault_at_restart():
    """Outside a cycle the boot latch is the MCU's to report; inside one, a cycle faulted and nobody reset it."""
    inside = {"t": 1.0, "cycle_id": 4, "state": "cut_G2", "code": BOOT_LATCH, "message": "rebooted"}
    got = startup_fault([], status(), set(), None, inside)
    assert got[:2] == (4, "unreset_fault")
    assert startup_fault([], status(), set(), None, {**inside, "cycle_id": None}) is None
