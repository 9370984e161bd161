"""Host <-> MCU motion protocol of the half-sheep cutting cell (see PROTOCOL.md).

Standalone: only the standard library and pyserial. Modules: ``codec`` (frames),
``axes`` (mm <-> motor counts), ``job`` (the motion job and host checks),
``link`` (the host side on pyserial: ``port``, the serial line, and
``session``, the protocol on it), ``sim`` (the simulated MCU).
"""

from .errors import McuError
from .job import CurveJob, MotionJob, Segment

__all__ = ["McuError", "CurveJob", "MotionJob", "Segment"]
