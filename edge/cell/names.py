"""The cell's words for its curves and states, shared by the state table, the steps and the motion planner."""

from __future__ import annotations

CURVES = ("G1", "G2", "G3", "G4", "G5")


def top_state(state: str) -> str:
    """'cut_G3' -> 'cut'."""
    return "cut" if state.startswith("cut_") else state


def curve_of(state: str) -> str | None:
    return state[4:] if state.startswith("cut_") else None
