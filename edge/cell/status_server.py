"""The line's read-only view of the cell: a Modbus TCP server (docs/MODBUS.md).

Holding and input registers share one block (FC3 and FC4 read the same
values). Every register is read-only: a write is answered with the Modbus
exception ILLEGAL ADDRESS, so nothing on the network can start, reset or move
the cell; commands come only from the wired buttons. The values are filled
at read time from the latest snapshot the main loop published; until the
first one, the server answers "starting".

pymodbus 3.16.1 answers a read it cannot decode (count 0 or above 125, a PDU
of the wrong length) with function code 0x80 and exception 01; FC3 and FC4
here decode any length and answer those with 0x83/0x84 and exception 03
(ILLEGAL DATA VALUE), as the Modbus specification asks.
"""

from __future__ import annotations

import asyncio
import struct
import threading
from dataclasses import dataclass

from pymodbus.constants import ExcCodes
from pymodbus.exceptions import NoSuchIdException
from pymodbus.pdu import ExceptionResponse
from pymodbus.pdu.bit_message import (ReadCoilsRequest, ReadDiscreteInputsRequest, WriteMultipleCoilsRequest,
                                      WriteSingleCoilRequest)
from pymodbus.pdu.register_message import (MaskWriteRegisterRequest, ReadHoldingRegistersRequest,
                                           ReadInputRegistersRequest, ReadWriteMultipleRegistersRequest,
                                           WriteMultipleRegistersRequest, WriteSingleRegisterRequest)
from pymodbus.server import ModbusTcpServer
from pymodbus.simulator import DataType, SimData, SimDevice

from .faults import BOOT_LATCH, fault_number
from .machine import PACKML, cell_code, packml_code

REGISTER_COUNT = 16
MAP_VERSION = 2
# Register 1 beyond the state table's codes (docs/MODBUS.md)
CELL_AWAITING_RESET = 8   # up, the MCU latched as it always boots: the operator's first reset
CELL_STARTING = 9         # the daemon is bringing its devices up: no state yet


def line_codes(state: str, last_fault: str | None, boot_latch: bool = False,
               fault_before: str | None = None) -> tuple[int, int, int]:
    """Registers 0, 1 and 6 (PackML state, cell state, fault number) for the cell's state.

    The daemon starts in fault when the MCU is latched, and an MCU always boots latched
    (``reset``): outside any cycle (``boot_latch``: Cell.boot_latch) that is the wait for the
    operator's first reset, which the line must not read as a fault, neither while it waits
    nor during the reset: register 6 keeps the fault before it (0 at boot). PackML Stopped is
    the state a machine powers up in and only Reset leaves."""
    latched = boot_latch and last_fault == BOOT_LATCH
    fault_no = fault_number(fault_before if latched else last_fault)
    if latched and state == "fault":
        return PACKML["stopped"], CELL_AWAITING_RESET, fault_no
    return packml_code(state), cell_code(state), fault_no


class _CheckedRead:
    """FC3/FC4 that decode a PDU of any length and refuse a bad one with exception 03."""

    def decode(self, data: bytes) -> None:
        self.address, self.count = struct.unpack(">HH", data) if len(data) == 4 else (0, 0)

    async def datastore_update(self, context, device_id: int):
        if device_id not in context.device_ids():  # pymodbus answers 0B, and logs one line, not a KeyError's trace
            raise NoSuchIdException(device_id)
        if not 1 <= self.count <= self.MAX_COUNT:      # also a PDU of the wrong length
            return ExceptionResponse(self.function_code, ExcCodes.ILLEGAL_VALUE)
        return await super().datastore_update(context, device_id)


class _ReadHolding(_CheckedRead, ReadHoldingRegistersRequest):
    pass


class _ReadInput(_CheckedRead, ReadInputRegistersRequest):
    pass


class _NoBits:
    """FC1/FC2: the map has no coils or discrete inputs (pymodbus would read its registers' bits as them)."""

    async def datastore_update(self, context, device_id: int):
        return ExceptionResponse(self.function_code, ExcCodes.ILLEGAL_FUNCTION)


class _ReadCoils(_NoBits, ReadCoilsRequest):
    pass


class _ReadDiscrete(_NoBits, ReadDiscreteInputsRequest):
    pass


class _NoWrite:
    """Every write, for any unit id: exception 02 (pymodbus answers another unit's with 04 and a traceback in
    the log, which any host on the line could then fill)."""

    async def datastore_update(self, context, device_id: int):
        return ExceptionResponse(self.function_code, ExcCodes.ILLEGAL_ADDRESS)


_WRITES = [type(f"_No{base.__name__}", (_NoWrite, base), {}) for base in (
    WriteSingleCoilRequest, WriteMultipleCoilsRequest, WriteSingleRegisterRequest, WriteMultipleRegistersRequest,
    MaskWriteRegisterRequest, ReadWriteMultipleRegistersRequest)]


MAX_CLIENTS = 16  # a line's SCADA, an HMI, a laptop: more connections than this are leaks or a flood


class _BoundedServer(ModbusTcpServer):
    """At most MAX_CLIENTS connected sockets: each new one closes the oldest past the limit, so idle clients
    that never hang up cannot use up the daemon's file descriptors (and with them its Modbus and serial
    reconnects). Counted when a connection has its socket: asyncio makes a burst's protocols first."""

    def callback_new_connection(self):
        handler = super().callback_new_connection()
        made = handler.connection_made

        def connection_made(transport):
            made(transport)
            live = [p for p in self.active_connections.values() if p.transport]
            for oldest in live[: max(0, len(live) - MAX_CLIENTS)]:
                oldest.close()

        handler.connection_made = connection_made
        return handler


@dataclass(frozen=True)
class StatusSnapshot:
    packml_state: int = PACKML["stopped"]    # the defaults are "starting"
    cell_state: int = CELL_STARTING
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
        regs[15] = MAP_VERSION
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
            self._server = _BoundedServer(device, address=(self.host, self.port),
                                          custom_pdu=[_ReadHolding, _ReadInput, _ReadCoils, _ReadDiscrete, *_WRITES])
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
