"""The line's read-only view of the cell: a Modbus TCP server (docs/MODBUS.md).

Holding and input registers share one block (FC3 and FC4 read the same
values). Every register is read-only: a write is answered with the Modbus
exception ILLEGAL ADDRESS, so nothing on the network can start, reset or move
the cell; commands come only from the wired buttons. The values are filled
at read time from the latest snapshot the main loop published.
"""

from __future__ import annotations

import asyncio
import threading
from dataclasses import dataclass

from pymodbus.server import ModbusTcpServer
from pymodbus.simulator import DataType, SimData, SimDevice

REGISTER_COUNT = 16


@dataclass(frozen=True)
class StatusSnapshot:
    packml_state: int = 0
    cell_state: int = 0
    curve: int = 0  # 1..5 while cutting G1..G5
    cycles_completed: int = 0
    cycles_faulted: int = 0
    fault_number: int = 0  # last fault, 0 = none since start
    heartbeat: int = 0
    interlock_bits: int = 0
    cycle_id: int = 0

    def registers(self) -> list[int]:
        regs = [0] * REGISTER_COUNT
        regs[0] = self.packml_state
        regs[1] = self.cell_state
        regs[2] = self.curve
        regs[3], regs[4] = (self.cycles_completed >> 16) & 0xFFFF, self.cycles_completed & 0xFFFF
        regs[5] = self.cycles_faulted & 0xFFFF
        regs[6] = self.fault_number
        regs[7] = self.heartbeat & 0xFFFF
        regs[8] = self.interlock_bits
        regs[9], regs[10] = (self.cycle_id >> 16) & 0xFFFF, self.cycle_id & 0xFFFF
        regs[15] = 1  # map version
        return regs


class StatusServer:
    def __init__(self, host: str, port: int, device_id: int = 1):
        self.host, self.port, self.device_id = host, port, device_id
        self._snapshot = StatusSnapshot()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._server: ModbusTcpServer | None = None
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None

    def publish(self, snapshot: StatusSnapshot) -> None:
        self._snapshot = snapshot  # one reference swap: safe across threads

    async def _fill(self, function_code, start_address, address, count, registers, set_values):
        if set_values is None:
            registers[:REGISTER_COUNT] = self._snapshot.registers()
        return None

    def _run(self) -> None:
        async def main():
            device = SimDevice(id=self.device_id, action=self._fill, simdata=[
                SimData(0, count=REGISTER_COUNT, values=0, datatype=DataType.REGISTERS, readonly=True)])
            self._server = ModbusTcpServer(device, address=(self.host, self.port))
            self._loop = asyncio.get_running_loop()
            await self._server.serve_forever(background=True)
            self._ready.set()
            await self._server.serving

        try:
            asyncio.run(main())
        except BaseException as exc:  # noqa: BLE001 - reported to start()
            self._error = exc
            self._ready.set()

    def start(self, timeout_s: float = 5.0) -> None:
        self._thread = threading.Thread(target=self._run, name="modbus-status", daemon=True)
        self._thread.start()
        if not self._ready.wait(timeout_s) or self._error:
            raise OSError(f"status server on {self.host}:{self.port} did not start: {self._error}")

    def stop(self) -> None:
        if self._loop and self._server:
            try:
                asyncio.run_coroutine_threadsafe(self._server.shutdown(), self._loop).result(2.0)
            except Exception:  # noqa: BLE001 - best effort at exit
                pass
        if self._thread:
            self._thread.join(2.0)
