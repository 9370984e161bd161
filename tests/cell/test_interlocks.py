"""Interlocks over real Modbus TCP on loopback (the simulated plant's pymodbus server); pure filters."""

from __future__ import annotations

import socket
import struct
import threading
import time
from dataclasses import replace

import pytest

from edge.cell.interlocks import HeartbeatMonitor, InputFilter, InterlockError, Interlocks, Outputs
from edge.cell.plant_sim import PlantIo
from edge.config import ModbusSection

from .helpers import free_port, wait_for

RAW = dict(start=False, reset=False, estop_ok=True, guard_closed=True, fixture_clamped=False,
           push_rod_retracted=True, push_rod_extended=False)


@pytest.mark.parametrize("button", ["start", "reset"])
def test_debounce_and_edges(button):
    pressed = f"{button}_pressed"
    f = InputFilter(debounce_s=0.03)
    s = f.update({**RAW, button: True}, 0.0)  # held at the first sample: baseline, no edge
    assert getattr(s, button) and not getattr(s, pressed)
    f = InputFilter(debounce_s=0.03)
    f.update(RAW, 0.0)
    assert not getattr(f.update({**RAW, button: True}, 0.01), button)  # not stable yet
    assert not getattr(f.update({**RAW, button: False}, 0.02), button)  # a bounce
    assert not getattr(f.update({**RAW, button: True}, 0.03), pressed)
    s = f.update({**RAW, button: True}, 0.07)
    assert getattr(s, button) and getattr(s, pressed)
    # an edge fires once: a button held (or stuck) is one press, never one per poll
    assert not any(getattr(f.update({**RAW, button: True}, 0.08 + 0.01 * k), pressed) for k in range(20))


def test_safety_trips_at_once_but_recovers_only_when_stable():
    f = InputFilter(debounce_s=0.05)
    f.update(RAW, 0.0)
    s = f.update({**RAW, "estop_ok": False}, 0.001)
    assert not s.estop_ok and not s.safe  # no debounce on the way to unsafe
    assert not f.update(RAW, 0.01).estop_ok
    assert not f.update(RAW, 0.05).estop_ok
    assert f.update(RAW, 0.07).estop_ok


def test_a_press_under_way_is_forgotten_until_the_button_is_released():
    f = InputFilter(debounce_s=0.03)
    f.update(RAW, 0.0)
    f.update({**RAW, "start": True}, 0.01)  # pressed, not yet through the debounce
    f.forget_press("start")
    assert not any(f.update({**RAW, "start": True}, 0.02 + 0.01 * k).start_pressed for k in range(10))
    f.update(RAW, 0.2)
    f.update(RAW, 0.25)  # released, and stable
    f.update({**RAW, "start": True}, 0.3)
    assert f.update({**RAW, "start": True}, 0.35).start_pressed
    f.forget_press("reset")  # nothing under way: nothing changes
    assert not f.update(RAW, 0.4).reset_pressed


def test_heartbeat_monitor():
    h = HeartbeatMonitor(timeout_s=1.0)
    assert h.update(5, 0.0) and h.update(5, 0.9) and not h.update(5, 1.1)
    assert h.update(6, 1.2)


def _coils(cfg: ModbusSection) -> dict[str, bool]:
    """The device's coils as they are now, read by a second master (the plant's own view lags a step)."""
    from pymodbus.client import ModbusTcpClient

    c = ModbusTcpClient(cfg.host, port=cfg.port, timeout=1)
    assert c.connect()
    try:
        names = list(Outputs.__dataclass_fields__)
        addrs = {n: getattr(cfg.outputs, n) for n in names}
        bits = c.read_coils(0, count=max(addrs.values()) + 1, device_id=cfg.device_id).bits
        return {n: bool(bits[a]) for n, a in addrs.items()}
    finally:
        c.close()


@pytest.fixture
def plant():
    cfg = replace(ModbusSection(), host="127.0.0.1", port=free_port(), timeout_s=0.2)
    io = PlantIo(cfg, push_rod_travel_s=0.2, clamp_s=0.05)
    io.start()
    yield cfg, io
    io.stop()


def test_inputs_outputs_and_heartbeats_over_modbus(plant):
    cfg, io = plant
    il = Interlocks(cfg)
    il.connect()
    s = wait_for(lambda: (st := il.poll()).estop_ok and st, what="first inputs")
    assert s.guard_closed and s.push_rod_retracted and not s.push_rod_extended and not s.fixture_clamped
    io.clamp(True)
    wait_for(lambda: il.poll().fixture_clamped, what="clamp")
    io.press("start")
    assert wait_for(lambda: il.poll().start_pressed, what="start edge")
    il.set_outputs(Outputs(push_rod_extend=True, light_amber=True, cell_busy=True))
    wait_for(lambda: il.poll().push_rod_extended, 3, what="rod extended")
    assert io.outputs["light_amber"] and io.outputs["cell_busy"] and not io.outputs["light_red"]
    il.set_outputs(Outputs())
    wait_for(lambda: il.poll().push_rod_retracted, 3, what="rod retracted")
    wait_for(lambda: (il.poll(), io.pc_heartbeat)[1] > 2, what="our heartbeat on the I/O side")
    io.set(guard_closed=False)
    assert wait_for(lambda: not il.poll().guard_closed, what="guard open")
    il.close()


def test_safe_off_writes_the_safe_outputs_at_once_whatever_was_set(plant):
    """The fault path's write and the only one at exit: not the outputs last asked for."""
    cfg, io = plant
    il = Interlocks(cfg)
    il.connect()
    il.set_outputs(Outputs(push_rod_extend=True, light_amber=True, cell_busy=True))
    il.poll()
    wait_for(lambda: io.outputs["push_rod_extend"], what="the rod's output on")
    il.safe_off()  # no poll after it
    wait_for(lambda: not io.outputs["push_rod_extend"] and io.outputs["light_red"] and io.outputs["cell_fault"],
             what="the safe outputs")
    assert not io.outputs["light_amber"] and not io.outputs["cell_busy"]
    il.close()


def test_outputs_a_device_dropped_are_written_again_while_unchanged(plant):
    """A coupler's fieldbus watchdog, or another master, can clear the coils without a reconnect."""
    from pymodbus.client import ModbusTcpClient

    cfg, io = plant
    il = Interlocks(cfg)
    il.connect()
    il.set_outputs(Outputs(light_green=True, cell_ready=True))
    il.poll()
    wait_for(lambda: io.outputs["light_green"], what="green on")
    other = ModbusTcpClient(cfg.host, port=cfg.port, timeout=1)
    assert other.connect()
    other.write_coils(cfg.outputs.light_green, [False], device_id=cfg.device_id)
    other.close()
    wait_for(lambda: not io.outputs["light_green"], what="green cleared by the other master")
    time.sleep(0.6)  # past OUTPUT_REFRESH_S
    il.poll()
    wait_for(lambda: io.outputs["light_green"], what="green written again")
    il.close()


def test_a_button_held_while_the_link_was_down_is_not_a_press_when_it_comes_back(plant):
    """After a reconnect the first reading is the baseline again, as at start: a button stuck or held
    through the outage must not start a cycle (or reset a fault) once the link is back."""
    cfg, io = plant
    il = Interlocks(cfg)
    il.connect()
    wait_for(lambda: il.poll().estop_ok, what="first inputs")
    io.kill_server()
    with pytest.raises(InterlockError):
        for _ in range(50):
            il.poll()
    io.set(start_until=time.monotonic() + 60.0, reset_until=time.monotonic() + 60.0)
    io.restart_server()
    wait_for(lambda: _polls(il), 5, 0.1, what="reconnect")
    seen = []
    end = time.monotonic() + 0.3  # several debounce times
    while time.monotonic() < end:
        s = il.poll()
        seen.append((s.start, s.start_pressed, s.reset_pressed))
        time.sleep(0.01)
    assert any(start for start, _, _ in seen)  # held, and read as held
    assert not any(p or r for _, p, r in seen)
    il.close()


def test_loss_of_connection_is_a_fault_and_recovers(plant):
    cfg, io = plant
    il = Interlocks(cfg)
    il.connect()
    il.poll()
    io.kill_server()
    with pytest.raises(InterlockError) as e:
        for _ in range(50):
            il.poll()
    assert e.value.code == "modbus_lost" and not il.connected
    io.restart_server()
    wait_for(lambda: _polls(il), 5, 0.1, what="reconnect")
    assert il.connected


def _heartbeat_frozen(cfg, io) -> Interlocks:
    """A link polled once, and then the I/O side's heartbeat stopped."""
    il = Interlocks(replace(cfg, heartbeat_timeout_s=0.3))
    il.connect()
    il.poll()
    io.set(heartbeat_frozen=True)
    return il


def test_frozen_io_heartbeat_is_a_fault_also_after_the_reconnect(plant):
    cfg, io = plant
    il = _heartbeat_frozen(cfg, io)
    with pytest.raises(InterlockError) as e:
        wait_for(lambda: il.poll() and False, 3, what="heartbeat fault")
    assert e.value.code == "modbus_heartbeat"
    time.sleep(0.6)  # the link is reopened on a later poll
    with pytest.raises(InterlockError) as e:
        il.poll()  # before: the reconnect forgot the old value and passed the device for heartbeat_timeout_s
    assert e.value.code == "modbus_heartbeat"
    io.set(heartbeat_frozen=False)
    time.sleep(0.6)
    wait_for(lambda: _polls(il), 3, 0.05, what="a counting heartbeat after the reconnect")


class SlowRelay:
    """A TCP relay on loopback that holds each of the device's replies ``delay_s`` (a slow coupler)."""

    def __init__(self, target_port: int, delay_s: float):
        self.target_port, self.delay_s = target_port, delay_s
        self.port = free_port()
        self._srv = socket.create_server(("127.0.0.1", self.port))
        self._stop = threading.Event()
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self):
        self._srv.settimeout(0.1)
        while not self._stop.is_set():
            try:
                client, _ = self._srv.accept()
            except OSError:
                continue
            upstream = socket.create_connection(("127.0.0.1", self.target_port))
            threading.Thread(target=self._pump, args=(client, upstream, False), daemon=True).start()
            threading.Thread(target=self._pump, args=(upstream, client, True), daemon=True).start()

    def _pump(self, src, dst, replies: bool):
        try:
            while data := src.recv(4096):
                if replies:
                    time.sleep(self.delay_s)  # read each time: a test can slow a device down mid-run
                dst.sendall(data)
        except OSError:
            pass
        finally:
            for s in (src, dst):
                s.close()

    def close(self):
        self._stop.set()
        self._srv.close()


def test_a_device_slow_on_every_request_is_a_fault(plant):
    """Each reply under timeout_s, but the poll's requests together over it: the loop would run at a few Hz."""
    cfg, io = plant
    relay = SlowRelay(cfg.port, delay_s=0.06)
    try:
        il = Interlocks(replace(cfg, port=relay.port, timeout_s=0.1))
        il.connect()
        with pytest.raises(InterlockError) as e:
            il.poll()  # two reads, 120 ms
        assert e.value.code == "modbus_lost" and "to answer one poll" in e.value.message
        fast = Interlocks(replace(cfg, timeout_s=0.1))  # the same device without the relay: fine
        fast.connect()
        fast.poll()
        fast.close()
    finally:
        relay.close()


def test_the_fault_path_reaches_the_coils_after_a_poll_that_failed(plant):
    """A slow poll closes the link; the fault's safe_off must not wait for a later poll's reconnect to take
    the push rod's output off (it kept the rod extending for half a second)."""
    cfg, io = plant
    relay = SlowRelay(cfg.port, delay_s=0.0)
    try:
        il = Interlocks(replace(cfg, port=relay.port, timeout_s=0.1))
        il.connect()
        il.set_outputs(Outputs(push_rod_extend=True, light_amber=True, cell_busy=True))
        il.poll()
        assert _coils(cfg)["push_rod_extend"]
        relay.delay_s = 0.06
        with pytest.raises(InterlockError):
            il.poll()  # its two reads take 120 ms: a fault, and the link closed
        assert not il.connected and _coils(cfg)["push_rod_extend"]
        t0 = time.monotonic()
        il.safe_off()  # no poll after it
        took = time.monotonic() - t0
        coils = _coils(cfg)
        assert not coils["push_rod_extend"] and coils["light_red"] and coils["cell_fault"] and not coils["cell_busy"]
        assert took < 0.3 and il.connected
        il.close()
    finally:
        relay.close()


def test_safe_off_with_the_device_gone_returns_without_raising(plant):
    cfg, io = plant
    il = Interlocks(cfg)
    io.kill_server()
    t0 = time.monotonic()
    il.safe_off()
    assert not il.connected and time.monotonic() - t0 < 2 * cfg.timeout_s + 0.5


def test_the_rod_is_not_told_to_extend_in_the_poll_that_reads_the_guard_open(plant):
    """The poll reads before it writes; the guard read open in it keeps the rod's output off, whatever the
    cell asked for before it saw the reading."""
    cfg, io = plant
    il = Interlocks(cfg)
    il.connect()
    il.poll()
    io.set(guard_closed=False)
    time.sleep(0.05)
    il.set_outputs(Outputs(push_rod_extend=True, light_amber=True, cell_busy=True))
    assert not il.poll().guard_closed
    coils = _coils(cfg)
    assert not coils["push_rod_extend"] and coils["light_amber"]  # the rest of the outputs as asked
    io.set(guard_closed=True)
    wait_for(lambda: il.poll().guard_closed and _coils(cfg)["push_rod_extend"], what="extend once the guard is closed")
    il.close()


def test_a_frozen_heartbeat_writes_nothing_in_its_poll(plant):
    cfg, io = plant
    il = _heartbeat_frozen(cfg, io)
    time.sleep(0.05)
    il.poll()  # the frozen count seen (the plant may have counted once more before it froze)
    time.sleep(0.4)
    il.set_outputs(Outputs(push_rod_extend=True))
    with pytest.raises(InterlockError) as e:
        il.poll()
    assert e.value.code == "modbus_heartbeat" and not _coils(cfg)["push_rod_extend"]


def test_a_poll_of_slow_answers_ends_within_twice_the_timeout(plant):
    """Each request is given what is left of the poll's timeout: replies held 180 ms each against a 200 ms
    timeout end the poll at the second one (before: each request had the whole timeout again, and the poll
    ran 360 ms and more with the outputs' writes, the interlocks unwatched all that while)."""
    cfg, io = plant
    relay = SlowRelay(cfg.port, delay_s=0.18)
    try:
        il = Interlocks(replace(cfg, port=relay.port, timeout_s=0.2))
        il.connect()
        t0 = time.monotonic()
        with pytest.raises(InterlockError) as e:
            il.poll()
        took = time.monotonic() - t0
        assert e.value.code == "modbus_lost"
        assert took < 0.3, took  # two requests' worth before: 0.36 s
    finally:
        relay.close()


def test_a_connection_dropped_mid_poll_is_not_reported_as_slowness():
    """A device that answers the first read and then drops the connection: modbus_lost naming what happened,
    not "took longer than modbus.timeout_s" (that is for a poll that ran out of its time)."""
    srv = socket.create_server(("127.0.0.1", 0))
    port = srv.getsockname()[1]

    def serve():
        conn, _ = srv.accept()
        with conn:
            head = conn.recv(260)
            tid, _, _, unit, fc = struct.unpack(">HHHBB", head[:8])
            body = bytes([fc, 1, 0b1100])  # the inputs: e-stop ok, guard closed
            conn.sendall(struct.pack(">HHHB", tid, 0, len(body) + 1, unit) + body)
            conn.recv(260)  # the heartbeat's read: dropped unanswered

    threading.Thread(target=serve, daemon=True).start()
    il = Interlocks(replace(ModbusSection(), host="127.0.0.1", port=port, timeout_s=0.5))
    il.connect()
    t0 = time.monotonic()
    with pytest.raises(InterlockError) as e:
        il.poll()
    assert e.value.code == "modbus_lost" and time.monotonic() - t0 < 0.4
    assert "took longer" not in e.value.message, e.value.message
    srv.close()


def test_an_answer_with_too_few_values_is_a_modbus_fault_not_a_crash():
    """A device answering the inputs' read with no bits at all (a byte count of 0)."""
    srv = socket.create_server(("127.0.0.1", 0))
    port = srv.getsockname()[1]

    def serve():
        conn, _ = srv.accept()
        with conn:
            while head := conn.recv(260):
                tid, _, _, unit, fc = struct.unpack(">HHHBB", head[:8])
                body = bytes([fc, 0]) if fc in (1, 2, 3, 4) else head[7:12]  # reads: empty; writes: echoed
                conn.sendall(struct.pack(">HHHB", tid, 0, len(body) + 1, unit) + body)

    threading.Thread(target=serve, daemon=True).start()
    il = Interlocks(replace(ModbusSection(), host="127.0.0.1", port=port, timeout_s=0.5))
    il.connect()
    with pytest.raises(InterlockError) as e:
        il.poll()  # before: IndexError, past the cell's Modbus handling
    assert e.value.code in ("modbus_refused", "modbus_lost") and not il.connected
    srv.close()


def _polls(il) -> bool:
    try:
        il.poll()
        return True
    except InterlockError:
        return False


def poll(f, pattern, period_s=0.02, t0=0.0, name="fixture_clamped"):
    """Feed the filter one reading of ``name`` per poll; the times at which the cell sees it lost."""
    seen = []
    for k, met in enumerate(pattern):
        t = t0 + (k + 1) * period_s
        if not getattr(f.update({**RAW, name: met}, t), name):
            seen.append(t)
    return seen


def clamped_filter(name="fixture_clamped"):
    f = InputFilter(debounce_s=0.03)
    f.update({**RAW, name: True}, 0.0)
    return f


@pytest.mark.parametrize("name", ["fixture_clamped", "push_rod_retracted"])
def test_a_need_that_chatters_is_lost(name):
    """Both are needs of every cut that a shaken sensor bounces; the push rod's switch, lost two polls in three,
    before: never seen lost (each retracted reading cleared the pending change), and the cut went on."""
    seen = poll(clamped_filter(name), [k % 2 == 1 for k in range(50)], name=name)  # lost every other 50 Hz poll
    assert seen and seen[0] <= 0.02 + 4 * 0.03 + 1e-9  # within four debounce times of the first lost reading
    assert seen == [t for t in (0.02 * (k + 1) for k in range(50)) if t >= seen[0] - 1e-9]  # and stays lost
    assert poll(clamped_filter(name), [k % 3 == 0 for k in range(50)], name=name)  # lost two polls in three
    assert not poll(clamped_filter(name), [k % 3 != 0 for k in range(150)], name=name)  # one in three: bounces
    assert not poll(clamped_filter(name), [True] * 10 + [False] + [True] * 50, name=name)  # a lone bounce never


def test_a_steady_release_counts_after_the_debounce_as_before():
    seen = poll(clamped_filter(), [False] * 10)
    assert seen[0] == pytest.approx(0.06)  # the first poll 30 ms or more after the first released reading (0.02 s)
