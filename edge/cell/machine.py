"""The cell's state machine, declared as data (``transitions``' HierarchicalMachine).

    idle -> fixture_check -> capture -> plan -> cut (G1 .. G5) -> push_out -> idle
    any state -> fault;  fault -> idle only on the operator's reset with every interlock healthy

``STATES`` is the one table of states (name, PackML code, the cell's own
code on the Modbus map); ``TRANSITIONS`` the one table of transitions. The
callbacks live on the model (the daemon): ``on_state_change`` after every
transition, the condition ``reset_allowed`` guarding the way out of fault.
docs/STATES.md documents both tables.
"""

from __future__ import annotations

from transitions.extensions import HierarchicalMachine

CURVES = ("G1", "G2", "G3", "G4", "G5")

# PackML (ISA-TR88.00.02) state numbers used here
PACKML = {"stopped": 2, "starting": 3, "idle": 4, "execute": 6, "aborted": 9, "completing": 16}

# state, PackML state, cell state code (Modbus register 1)
STATES: tuple[tuple[str, str, int], ...] = (
    ("idle", "idle", 1),
    ("fixture_check", "starting", 2),
    ("capture", "execute", 3),
    ("plan", "execute", 4),
    ("cut", "execute", 5),  # sub-states cut_G1 .. cut_G5
    ("push_out", "completing", 6),
    ("fault", "aborted", 7),
)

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
    ("reset", "fault", "idle", "reset_allowed"),
)

WORKING = ("fixture_check", "capture", "plan", "cut", "push_out")  # guard must stay closed


def top_state(state: str) -> str:
    """'cut_G3' -> 'cut'."""
    return state.split("_G")[0] if state.startswith("cut_") else state


def curve_of(state: str) -> str | None:
    return state[4:] if state.startswith("cut_") else None


def packml_code(state: str) -> int:
    top = top_state(state)
    for name, packml, _ in STATES:
        if name == top:
            return PACKML[packml]
    return PACKML["stopped"]


def cell_code(state: str) -> int:
    top = top_state(state)
    return next((code for name, _, code in STATES if name == top), 0)


def build_machine(model, initial: str = "idle") -> HierarchicalMachine:
    states = [{"name": "cut", "children": list(CURVES), "initial": "G1"} if name == "cut" else name
              for name, _, _ in STATES]
    transitions = [{"trigger": t, "source": s, "dest": d, **({"conditions": c} if c else {})}
                   for t, s, d, c in TRANSITIONS]
    return HierarchicalMachine(model=model, states=states, transitions=transitions, initial=initial,
                               auto_transitions=False, after_state_change="on_state_change",
                               ignore_invalid_triggers=False)
