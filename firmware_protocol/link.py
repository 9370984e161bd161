"""The host side of PROTOCOL.md: ``McuLink`` and its types, from the two modules that make it up.

- ``firmware_protocol.port``: the serial line (transport): opening and
  reopening the port, timed writes, reads that never wait, STOP first;
- ``firmware_protocol.session``: the protocol's session on it: handshake,
  statuses, job streaming, STOP and CLEAR, the faults raised through
  ``poll`` (its docstring is the contract with the cell).

This module keeps the name the rest of the code imports.
"""

from __future__ import annotations

from .port import Port
from .session import MAX_JOB_FRAMES, UNKNOWN, McuInfo, McuLink, McuStatus, PreparedJob

__all__ = ["MAX_JOB_FRAMES", "UNKNOWN", "McuInfo", "McuLink", "McuStatus", "Port", "PreparedJob"]
