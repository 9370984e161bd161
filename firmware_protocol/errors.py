"""The link's one exception type.

Same shape as ``edge.errors.EdgeError`` (``.code``, ``.message``, ``.to_json()``)
without importing ``edge``: this package is standalone so the MCU side and
bench tools can use it alone. The cell wraps it into its own fault type.

Codes raised by this package:

- ``job_rejected``      host-side check of a MotionJob failed (message says why)
- ``mcu_busy``          a job is still streaming/executing (start_job), or the MCU is
                        running (clear_fault: stop() first)
- ``mcu_fault_<code>``  the MCU latched a fault: ``limit``, ``stall``, ``watchdog``,
                        ``checksum_storm``, ``buffer_overflow``, ``reset``,
                        ``protocol``, ``bad_segment``, ``session``
- ``mcu_reset``         the MCU's boot id changed (it rebooted) during a session
- ``link_lost``         the serial port failed or disappeared
- ``link_timeout``      the MCU fell silent (no frame within ``silence_timeout_s``)
- ``handshake_failed``  no valid INFO answer to HELLO in time
- ``version_mismatch``  the MCU speaks another protocol version
- ``axis_mismatch``     the MCU's lead / counts per revolution differ from ours
- ``not_open``          the link is not open
- ``clear_failed``      CLEAR did not bring the MCU to idle in time (axes still moving?)
"""

from __future__ import annotations


class McuError(Exception):
    def __init__(self, code: str, message: str):
        super().__init__(f"{code}: {message}")
        self.code = code
        self.message = message

    def to_json(self) -> dict[str, str]:
        return {"code": self.code, "message": self.message}
