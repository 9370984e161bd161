"""The simulated MCU: ``core`` (protocol state machine), ``motion`` (axes),
``wire`` (baud pacing, fault injection), ``__main__`` (the pty server),
``process`` (start it as a child process)."""

from .core import McuCore, SimConfig
from .process import SimProcess, read_exec_log

__all__ = ["McuCore", "SimConfig", "SimProcess", "read_exec_log"]
