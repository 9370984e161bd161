"""The line's status map, read by an independent Modbus client (pyModbusTCP), and proved read-only."""

from __future__ import annotations

import os
import socket
import struct
import time

import pytest

from edge.cell.faults import FAULTS, fault_number
from edge.cell.machine import packml_code
from edge.cell.status_server import (CELL_AWAITING_RESET, CELL_STARTING, MAP_VERSION, REGISTER_COUNT,
                                     StatusServer, StatusSnapshot, line_codes)

from .helpers import free_port, wait_for
from pyModbusTCP.client import ModbusClient


@pytest.fixture
def server():
    srv = StatusServer("127.0.0.1", free_port(), device_id=1)
    srv.start()
    yield srv
    srv.stop()


def test_independent_client_reads_the_documented_map(server):
    server.publish(StatusSnapshot(packml_state=packml_code("cut_G3"), cell_state=5, curve=3,
                                  cycles_completed=70000, cycles_faulted=4, fault_number=fault_number("estop"),
                                  heartbeat=4242, interlock_bits=0b1100011, cycle_id=70005))
    c = ModbusClient(host="127.0.0.1", port=server.port, unit_id=1, timeout=2.0)
    regs = wait_for(lambda: c.read_input_registers(0, REGISTER_COUNT), what="input registers")
    assert regs[0] == 6  # PackML Execute
    assert regs[1] == 5 and regs[2] == 3
    assert (regs[3] << 16) | regs[4] == 70000  # uint32, high word first
    assert regs[5] == 4 and regs[6] == FAULTS["estop"][0] and regs[7] == 4242
    assert regs[8] == 0b1100011 and (regs[9] << 16) | regs[10] == 70005 and regs[15] == MAP_VERSION == 2
    assert c.read_holding_registers(0, REGISTER_COUNT) == regs  # FC3 reads the same block
    server.publish(StatusSnapshot(packml_state=packml_code("fault"), heartbeat=4243))
    assert c.read_input_registers(0, 8)[0] == 9 and c.read_input_registers(7, 1) == [4243]
    c.close()


def test_nothing_is_writable_from_the_network(server):
    c = ModbusClient(host="127.0.0.1", port=server.port, unit_id=1, timeout=2.0)
    server.publish(StatusSnapshot(packml_state=4, cell_state=1))
    for addr in range(REGISTER_COUNT):
        assert not c.write_single_register(addr, 1)
        assert c.last_except == 2  # ILLEGAL DATA ADDRESS
    assert not c.write_multiple_registers(0, [6, 5, 3])
    assert not c.write_single_coil(0, True)
    assert c.read_input_registers(0, 2) == [4, 1]
    c.close()


def test_fault_numbers_are_stable_and_never_zero():
    assert fault_number(None) == 0
    assert len({n for n, _ in FAULTS.values()}) == len(FAULTS)  # one number per listed code
    assert fault_number("mcu_fault_stall") == 60 and fault_number("camera_lost") == 20
    assert fault_number("depth_all_invalid") == 20 and fault_number("depth_invalid") == 46
    assert fault_number("something_new") == 99


def test_starting_is_served_before_the_first_snapshot(server):
    c = ModbusClient(host="127.0.0.1", port=server.port, unit_id=1, timeout=2.0)
    regs = wait_for(lambda: c.read_input_registers(0, REGISTER_COUNT), what="input registers")
    assert regs[0] == 2 and regs[1] == CELL_STARTING == 9     # PackML Stopped, cell "starting"
    assert regs[2:15] == [0] * 13 and regs[15] == MAP_VERSION
    c.close()


@pytest.mark.parametrize("state, fault, boot_latch, before, codes", [
    ("fault", "mcu_fault_reset", True, None, (2, CELL_AWAITING_RESET, 0)),   # the MCU's boot latch
    ("resetting", "mcu_fault_reset", True, None, (15, 10, 0)),  # its reset: still no fault
    ("fault", "mcu_fault_reset", True, "guard_open", (2, CELL_AWAITING_RESET, 2)),  # rebooted later: the one before
    ("fault", "mcu_fault_reset", False, None, (9, 7, 60)),  # latched found at a cycle's start: a fault
    ("resetting", "mcu_fault_reset", False, None, (15, 10, 60)),
    ("fault", "mcu_reset", False, None, (9, 7, 61)),           # rebooted under the running cell
    ("fault", "mcu_fault_watchdog", False, None, (9, 7, 60)),  # found latched in another fault
    ("fault", "unfinished_cycle", False, None, (9, 7, 80)),
    ("idle", None, False, None, (4, 1, 0)),
    ("cut_G2", None, False, None, (6, 5, 0)),
])
def test_waiting_for_the_first_reset_is_not_a_fault(state, fault, boot_latch, before, codes):
    assert line_codes(state, fault, boot_latch, before) == codes


def _raw(port, pdu, unit=1):
    """One Modbus/TCP request as bytes on a socket: the reply's PDU (no client library in between)."""
    with socket.create_connection(("127.0.0.1", port), timeout=2.0) as s:
        s.sendall(struct.pack(">HHHB", 7, 0, len(pdu) + 1, unit) + pdu)
        head = s.recv(7)
        tid, _, length, _ = struct.unpack(">HHHB", head)
        body = b""
        while len(body) < length - 1:
            body += s.recv(length - 1 - len(body))
        assert tid == 7
        return body


@pytest.mark.parametrize("name, pdu", [
    ("count 0", b"\x00\x00\x00\x00"), ("count 2000", b"\x00\x00\x07\xd0"), ("count 126", b"\x00\x00\x00\x7e"),
    ("truncated", b"\x00\x00"), ("nothing after the function code", b""), ("one byte too many", b"\x00\x00\x00\x01\x00"),
])
def test_bad_read_requests_get_illegal_data_value(server, name, pdu):
    for fc in (3, 4):
        assert _raw(server.port, bytes([fc]) + pdu) == bytes([fc | 0x80, 3]), (fc, name)
    # and the server still answers a good request afterwards (on a new connection)
    assert _raw(server.port, b"\x03\x00\x0f\x00\x01") == b"\x03\x02" + struct.pack(">H", MAP_VERSION)


def test_reads_beyond_the_map_get_illegal_data_address(server):
    assert _raw(server.port, b"\x03\x00\x0a\x00\x07") == b"\x83\x02"    # 10..16: one past the map
    assert _raw(server.port, b"\x04\x00\x00\x00\x7d") == b"\x84\x02"
    assert _raw(server.port, b"\x03\x00\x0a\x00\x06")[:2] == b"\x03\x0c"  # 10..15: 6 registers


def test_a_read_for_another_unit_id_gets_gateway_target_failed(server, caplog):
    """A SCADA set to the wrong unit id: exception 0B, not a device failure with a traceback in the log."""
    assert _raw(server.port, b"\x03\x00\x00\x00\x02", unit=7) == b"\x83\x0b"
    assert _raw(server.port, b"\x04\x00\x00\x00\x02", unit=0) == b"\x84\x0b"
    assert _raw(server.port, b"\x03\x00\x00\x00\x02")[:2] == b"\x03\x04"  # its own unit id as before
    assert "Traceback" not in caplog.text


@pytest.mark.parametrize("unit", [1, 7, 0])
def test_every_write_for_any_unit_id_gets_illegal_data_address(server, caplog, unit):
    """MODBUS.md: every write gets 02, a write for another unit id as well (before: 04 and a traceback
    in the daemon's log per request)."""
    writes = [b"\x05\x00\x00\xff\x00", b"\x06\x00\x00\x00\x01", b"\x0f\x00\x00\x00\x01\x01\x01",
              b"\x10\x00\x00\x00\x01\x02\x00\x01", b"\x16\x00\x00\xff\xff\x00\x00",
              b"\x17\x00\x00\x00\x01\x00\x00\x00\x01\x02\x00\x01"]
    for pdu in writes:
        assert _raw(server.port, pdu, unit=unit) == bytes([pdu[0] | 0x80, 2]), pdu
    assert "Traceback" not in caplog.text
    assert _raw(server.port, b"\x03\x00\x00\x00\x02")[:2] == b"\x03\x04"


def test_the_map_has_no_coils_or_discrete_inputs(server):
    assert _raw(server.port, b"\x01\x00\x00\x00\x08") == b"\x81\x01"  # before: its registers' bits, as coils
    assert _raw(server.port, b"\x02\x00\x00\x00\x08") == b"\x82\x01"


def test_idle_clients_that_never_hang_up_cannot_use_up_the_daemons_files(server):
    """Each held connection is a file descriptor; past MAX_CLIENTS the oldest is closed."""
    from edge.cell.status_server import MAX_CLIENTS

    fds = lambda: len(os.listdir("/proc/self/fd"))  # noqa: E731
    before = fds()
    held = []
    for _ in range(4 * MAX_CLIENTS):  # a burst: all connecting before the server's loop accepts one
        c = socket.socket()
        c.setblocking(False)
        c.connect_ex(("127.0.0.1", server.port))
        held.append(c)
    try:
        time.sleep(0.5)
        # ours are 4 x MAX_CLIENTS; the server's side may hold at most MAX_CLIENTS (before: one per client)
        assert fds() - before <= len(held) + MAX_CLIENTS + 2
        assert _raw(server.port, b"\x03\x00\x00\x00\x02")[:2] == b"\x03\x04"  # a new client is still served
    finally:
        for c in held:
            c.close()
