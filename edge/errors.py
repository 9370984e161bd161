"""Faults with stable codes.

Every fault the cell can report carries a ``code`` (lower_snake_case, stable:
the line's PLC and the journal key on it) and a human-readable ``message``.
Each boundary subclasses EdgeError; docs/FAULTS.md lists the codes.
"""

from __future__ import annotations


class EdgeError(Exception):
    code: str = "internal_error"

    def __init__(self, code: str, message: str):
        super().__init__(f"{code}: {message}")
        self.code = code
        self.message = message

    def to_json(self) -> dict[str, str]:
        return {"code": self.code, "message": self.message}


class PlanError(EdgeError):
    """The carcass was judged implausible or could not be planned: never cut."""
