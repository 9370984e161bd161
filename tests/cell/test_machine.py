"""The state machine table: the cycle, fault from everywhere, the reset guard, PackML codes, the columns."""

from __future__ import annotations

import pytest
from transitions import MachineError

from edge.cell import steps
from edge.cell.machine import (STATES, TRANSITIONS, WORKING, build_machine, cell_code, packml_code, spec_of,
                               top_state)


class Model:
    def __init__(self, healthy=True):
        self.healthy = healthy
        self.seen = []

    def reset_allowed(self):
        return self.healthy

    def on_state_change(self):
        self.seen.append(self.state)



ALL = ["idle", "fixture_check", "capture", "plan", "cut_G1", "cut_G2", "cut_G3", "cut_G4", "cut_G5", "push_out"]


def test_the_cycle():
    m = Model()
    build_machine(m)
    for trigger in ("start", "clamped", "captured", "planned", *["curve_done"] * 5, "pushed_out"):
        getattr(m, trigger)()
    assert m.seen == ALL[1:] + ["idle"]


@pytest.mark.parametrize("state", ALL + ["fault"])
def test_fault_from_every_state(state):
    m = Model()
    if state.startswith("cut_"):
        build_machine(m, initial="plan")
        m.planned()
        while m.state != state:
            m.curve_done()
    else:
        build_machine(m, initial=state)
    m.fail()
    assert m.state == "fault"


def test_reset_only_from_fault_and_only_when_healthy():
    m = Model(healthy=False)
    build_machine(m, initial="fault")
    assert m.reset() is False and m.state == "fault"
    m.healthy = True
    assert m.reset() and m.state == "resetting"
    m.reset_done()
    assert m.state == "idle"
    with pytest.raises(MachineError):
        m.reset()  # not from idle
    with pytest.raises(MachineError):
        m.planned()  # no skipping ahead


def test_no_way_out_of_fault_but_reset():
    fault_exits = [t for t in TRANSITIONS if t[1] == "fault"]
    assert fault_exits == [("reset", "fault", "resetting", "reset_allowed")]
    assert [t for t in TRANSITIONS if t[1] == "resetting"] == [("reset_done", "resetting", "idle", None)]


def test_packml_codes():
    assert [packml_code(s) for s in ("idle", "fixture_check", "capture", "cut_G4", "push_out", "fault", "resetting")] \
        == [4, 3, 6, 6, 16, 9, 15]
    assert {top_state(s) for s in ALL} == {s.name for s in STATES} - {"fault", "resetting"}
    assert [cell_code(s) for s in ("idle", "cut_G2", "fault", "resetting")] == [1, 5, 7, 10]


def test_every_state_has_its_columns():
    for s in STATES:
        assert callable(s.on_tick) and callable(s.outputs)
        assert "estop_ok" in s.needs or s.name == "fault"  # the e-stop is watched everywhere but in fault
    # SAFETY.md's list, written out: a table that drops a need from a state fails here (before, WORKING was
    # made from the table itself, so a state without the guard simply left it)
    safe, clamped = {"estop_ok", "guard_closed"}, {"estop_ok", "guard_closed", "fixture_clamped", "push_rod_retracted"}
    assert {s.name: set(s.needs) for s in STATES} == {
        "idle": {"estop_ok"}, "fixture_check": safe, "capture": clamped, "plan": clamped, "cut": clamped,
        "push_out": safe, "fault": set(), "resetting": safe}
    assert WORKING == ("fixture_check", "capture", "plan", "cut", "push_out")
    for name in ("capture", "plan", "cut_G3"):
        assert "fixture_clamped" in spec_of(name).needs
    # a state that can wait for something has a deadline, and its own fault when it passes
    for name in ("fixture_check", "capture", "plan", "cut_G1", "push_out", "resetting"):
        s = spec_of(name)
        assert s.deadline_s is not None and s.on_deadline is not steps.no_deadline
    assert spec_of("idle").deadline_s is None and spec_of("fault").deadline_s is None


def test_no_dispatch_by_names_built_from_strings():
    import inspect

    from edge.cell import cell, steps as steps_mod
    for mod in (cell, steps_mod):
        src = inspect.getsource(mod)
        assert "getattr(self, f" not in src and "getattr(cell, f" not in src
