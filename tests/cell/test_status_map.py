"""The line's status map, read by an independent Modbus client (pyModbusTCP), and proved read-only."""

from __future__ import annotations

import pytest

from edge.cell.faults import FAULTS, fault_number
from edge.cell.machine import packml_code
from edge.cell.status_server import REGISTER_COUNT, StatusServer, StatusSnapshot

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
    assert regs[8] == 0b1100011 and (regs[9] << 16) | regs[10] == 70005 and regs[15] == 1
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
