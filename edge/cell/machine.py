"""The cell's state machine, declared as data: one table of states, one of transitions.

    idle -> fixture_check -> capture -> plan -> cut (G1 .. G5) -> push_out -> idle
    any state -> fault;  fault -> resetting (reset pressed, interlocks healthy) -> idle

``STATES`` has one row per state: its PackML state, the cell's code on the
Modbus map, the inputs it needs true (any false is a fault at once), the
outputs it drives, its deadline and the steps run on entering it and on
every tick (functions of the cell, in edge/cell/steps.py). ``TRANSITIONS``
is run by ``transitions``' HierarchicalMachine; ``on_state_change`` on the
model after every transition, ``reset_allowed`` guards the way out of fault.
docs/STATES.md documents both tables.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional

from transitions.extensions import HierarchicalMachine

from . import steps
from .interlocks import Outputs
from .names import CURVES, curve_of, top_state

__all__ = ["CURVES", "PACKML", "STATES", "TRANSITIONS", "WORKING", "StateSpec", "build_machine", "cell_code",
           "curve_of", "packml_code", "spec_of", "top_state"]

# PackML (ISA-TR88.00.02) state numbers used here
PACKML = {"stopped": 2, "starting": 3, "idle": 4, "resetting": 15, "execute": 6, "aborted": 9, "completing": 16}

BUSY_OUT = Outputs(light_amber=True, cell_busy=True)
FAULT_OUT = Outputs(light_red=True, cell_fault=True)

SAFE = ("estop_ok", "guard_closed")
# from the fixture check to the last curve: the carcass clamped and the push rod home (it shares the table)
CLAMPED = (*SAFE, "fixture_clamped", "push_rod_retracted")


@dataclass(frozen=True)
class StateSpec:
    name: str
    packml: str
    code: int                                   # the cell's state, Modbus register 1 (8, 9: status_server)
    needs: tuple[str, ...]                      # IoState fields that must read true
    outputs: Callable[[object], Outputs]        # of the cell, applied on entering and after every tick
    deadline_s: Optional[Callable[[object], float]]  # from entering the state (the whole cut for cut_G1..G5)
    on_enter: Optional[Callable[[object], None]]
    on_tick: Callable[[object], None]
    on_deadline: Callable[[object], Exception] = steps.no_deadline


def _const(out: Outputs) -> Callable[[object], Outputs]:
    return lambda cell: out


STATES: tuple[StateSpec, ...] = (
    StateSpec("idle", "idle", 1, ("estop_ok",), steps.idle_outputs, None, steps.enter_idle, steps.tick_idle),
    StateSpec("fixture_check", "starting", 2, SAFE, _const(BUSY_OUT), lambda c: c.cfg.cell.fixture_check_timeout_s,
              None, steps.tick_fixture_check, steps.fixture_check_expired),
    StateSpec("capture", "execute", 3, CLAMPED, _const(BUSY_OUT), lambda c: c.cfg.cell.capture_plan_timeout_s,
              steps.enter_capture, steps.tick_capture, steps.vision_expired),
    StateSpec("plan", "execute", 4, CLAMPED, _const(BUSY_OUT), steps.plan_deadline_s,
              steps.enter_plan, steps.tick_plan, steps.vision_expired),
    StateSpec("cut", "execute", 5, CLAMPED, _const(BUSY_OUT), steps.cut_deadline_s,  # sub-states cut_G1 .. cut_G5
              None, steps.tick_cut, steps.cut_expired),
    StateSpec("push_out", "completing", 6, SAFE, steps.push_out_outputs, lambda c: c.cfg.cell.push_out_timeout_s,
              steps.enter_push_out, steps.tick_push_out, steps.push_out_expired),
    StateSpec("fault", "aborted", 7, (), _const(FAULT_OUT), None, None, steps.tick_fault),
    StateSpec("resetting", "resetting", 10, SAFE, _const(FAULT_OUT), lambda c: c.cfg.cell.reset_timeout_s,
              steps.enter_resetting, steps.tick_resetting, steps.reset_expired),
)
_BY_NAME = {s.name: s for s in STATES}

# trigger, source, destination, condition
TRANSITIONS: tuple[tuple[str, str, str, str | None], ...] = (
    ("start", "idle", "fixture_check", None),
    ("clamped", "fixture_check", "capture", None),
    ("captured", "capture", "plan", None),
    ("planned", "plan", "cut", None),  # enters cut_G1
    *(("curve_done", f"cut_{a}", f"cut_{b}", None) for a, b in zip(CURVES, CURVES[1:])),
    ("curve_done", "cut_G5", "push_out", None),
    ("pushed_out", "push_out", "idle", None),
    ("fail", "*", "fault", None),
    ("reset", "fault", "resetting", "reset_allowed"),
    ("reset_done", "resetting", "idle", None),
)

WORKING = tuple(s.name for s in STATES if "guard_closed" in s.needs and s.name != "resetting")


def spec_of(state: str) -> StateSpec:
    return _BY_NAME[top_state(state)]


def packml_code(state: str) -> int:
    spec = _BY_NAME.get(top_state(state))
    return PACKML[spec.packml] if spec else PACKML["stopped"]


def cell_code(state: str) -> int:
    spec = _BY_NAME.get(top_state(state))
    return spec.code if spec else 0


def build_machine(model, initial: str = "idle") -> HierarchicalMachine:
    states = [{"name": "cut", "children": list(CURVES), "initial": "G1"} if s.name == "cut" else s.name
              for s in STATES]
    transitions = [{"trigger": t, "source": s, "dest": d, **({"conditions": c} if c else {})}
                   for t, s, d, c in TRANSITIONS]
    return HierarchicalMachine(model=model, states=states, transitions=transitions, initial=initial,
                               auto_transitions=False, after_state_change="on_state_change",
                               ignore_invalid_triggers=False)
