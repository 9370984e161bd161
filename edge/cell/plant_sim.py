"""The simulated plant: the cell's I/O as a real Modbus TCP server, a small plant model, a camera.

- ``PlantIo``: a pymodbus TCP server on loopback (3.16 simulator datastore,
  ``SimDevice``/``SimData``) holding the I/O map of the config, and the plant
  model that runs beside it in the same event loop: a push rod that takes
  ``push_rod_travel_s`` to travel and trips its limit switches, a fixture
  clamp, an e-stop circuit and a guard door, buttons that an operator
  presses (a pulse), and the I/O side's heartbeat counter. The server can be
  killed and restarted (the plant keeps its state).
- ``SimCamera``: the camera interface (``capture(bundle_dir) -> FrameBundle``)
  serving recorded or generated bundles in turn, written atomically to the
  cycle's folder, with injected failures (a capture that fails, an
  implausible carcass with its ribs gone).
(The simulated MCU is firmware_protocol's own, ``python -m firmware_protocol.sim``.)
"""

from __future__ import annotations

import asyncio
import os
import re
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pymodbus.server import ModbusTcpServer
from pymodbus.simulator import DataType, SimData, SimDevice

from edge.bundle import FrameBundle, read_bundle, write_bundle
from edge.config import ModbusSection
from edge.errors import EdgeError

FC_COILS, FC_DISCRETE, FC_HOLDING, FC_INPUT = 1, 2, 3, 4
PLANT_HZ = 200.0
# An operator holds a button a few tenths of a second: long enough to outlast the 30 ms debounce
# even when a loaded machine holds the daemon off its core for ~100 ms.
BUTTON_PULSE_S = 0.3
# A hand cannot press a button again the instant it let go; the daemon's debounce
# (30 ms by default) would rightly merge two presses closer than this.
BUTTON_GAP_S = 0.1


@dataclass
class PlantState:
    estop_ok: bool = True
    guard_closed: bool = True
    clamp_wanted: bool = False
    fixture_clamped: bool = False
    rod_pos: float = 0.0  # 0 retracted .. 1 extended
    start_until: float = 0.0  # button held until (monotonic)
    reset_until: float = 0.0
    heartbeat: int = 0
    heartbeat_frozen: bool = False
    rod_stuck: bool = False  # the push rod jams where it is


class PlantIo:
    """Modbus TCP I/O server + plant model, in one background thread with its own event loop."""

    def __init__(self, modbus: ModbusSection, host: str = "127.0.0.1", port: int = 0, *,
                 time_scale: float = 1.0, push_rod_travel_s: float = 1.5, clamp_s: float = 0.5):
        self.map = modbus
        self.host, self.port = host, port or modbus.port
        self.travel_s = push_rod_travel_s / time_scale
        self.clamp_s = clamp_s / time_scale
        self.plant = PlantState()
        self._lock = threading.Lock()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._server: ModbusTcpServer | None = None
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self._stopping = False
        self._clamp_at = 0.0
        self.outputs: dict[str, bool] = {}
        self.pc_heartbeat = 0

    def _device(self) -> SimDevice:
        m = self.map
        di = sorted(getattr(m.inputs, n) for n in m.inputs.__dataclass_fields__)
        co = sorted(getattr(m.outputs, n) for n in m.outputs.__dataclass_fields__)
        return SimDevice(id=m.device_id, simdata=(
            [SimData(0, count=max(co) + 1, values=False, datatype=DataType.BITS)],
            [SimData(0, count=max(di) + 1, values=False, datatype=DataType.BITS)],
            [SimData(0, count=m.registers.pc_heartbeat + 1, values=0, datatype=DataType.REGISTERS)],
            [SimData(0, count=m.registers.io_heartbeat + 1, values=0, datatype=DataType.REGISTERS)],
        ))

    # ------------------------------------------------------------ lifecycle

    def start(self) -> None:
        self._thread = threading.Thread(target=lambda: asyncio.run(self._main()), name="plant-io", daemon=True)
        self._thread.start()
        if not self._ready.wait(10):
            raise RuntimeError("plant I/O server did not start")

    async def _main(self) -> None:
        self._loop = asyncio.get_running_loop()
        await self._serve()
        self._ready.set()
        while not self._stopping:
            await self._step()
            await asyncio.sleep(1.0 / PLANT_HZ)
        if self._server:
            await self._server.shutdown()

    async def _serve(self) -> None:
        self._server = ModbusTcpServer(self._device(), address=(self.host, self.port))
        await self._server.serve_forever(background=True)

    def _call(self, coro):
        assert self._loop is not None
        return asyncio.run_coroutine_threadsafe(coro, self._loop).result(5)

    def kill_server(self) -> None:
        """The I/O device goes away (connections drop, nothing listens)."""
        async def down():
            if self._server:
                await self._server.shutdown()
                self._server = None
        self._call(down())

    def restart_server(self) -> None:
        self._call(self._serve())

    def stop(self) -> None:
        self._stopping = True
        if self._thread:
            self._thread.join(5)

    # ------------------------------------------------------------ the plant model

    async def _step(self) -> None:
        srv = self._server
        if srv is None:
            return
        now = time.monotonic()
        m = self.map
        coils = await srv.async_getValues(m.device_id, FC_COILS, 0, max(
            getattr(m.outputs, n) for n in m.outputs.__dataclass_fields__) + 1)
        self.outputs = {n: bool(coils[getattr(m.outputs, n)]) for n in m.outputs.__dataclass_fields__}
        self.pc_heartbeat = (await srv.async_getValues(m.device_id, FC_HOLDING, m.registers.pc_heartbeat, 1))[0]
        with self._lock:
            p = self.plant
            dt = 1.0 / PLANT_HZ
            extend = self.outputs["push_rod_extend"]
            rate = dt / self.travel_s if self.travel_s > 0 else 1.0
            if not p.rod_stuck:
                p.rod_pos = min(1.0, p.rod_pos + rate) if extend else max(0.0, p.rod_pos - rate)
            if p.clamp_wanted and not p.fixture_clamped and now >= self._clamp_at:
                p.fixture_clamped = True
            if not p.clamp_wanted:
                p.fixture_clamped = False
            if not p.heartbeat_frozen:
                p.heartbeat = (p.heartbeat + 1) & 0xFFFF
            inputs = {
                "start": now < p.start_until, "reset": now < p.reset_until,
                "estop_ok": p.estop_ok, "guard_closed": p.guard_closed, "fixture_clamped": p.fixture_clamped,
                "push_rod_retracted": p.rod_pos <= 0.0, "push_rod_extended": p.rod_pos >= 1.0,
            }
            beat = p.heartbeat
        for name, value in inputs.items():
            await srv.async_setValues(m.device_id, FC_DISCRETE, getattr(m.inputs, name), [value])
        await srv.async_setValues(m.device_id, FC_INPUT, m.registers.io_heartbeat, [beat])

    # ------------------------------------------------------------ what the operator does

    def press(self, button: str) -> None:
        """A pulse of BUTTON_PULSE_S, at least BUTTON_GAP_S after this button's last release."""
        with self._lock:
            released_at = getattr(self.plant, f"{button}_until")
        time.sleep(max(0.0, released_at + BUTTON_GAP_S - time.monotonic()))
        with self._lock:
            setattr(self.plant, f"{button}_until", time.monotonic() + BUTTON_PULSE_S)

    def clamp(self, on: bool = True) -> None:
        with self._lock:
            self.plant.clamp_wanted = on
            self._clamp_at = time.monotonic() + self.clamp_s

    def set(self, **values: bool) -> None:
        with self._lock:
            for k, v in values.items():
                setattr(self.plant, k, v)


class SimCamera:
    """Serves ``sources`` (bundle folders) in turn, by cycle number: the cell's ``cycle_NNNNNN`` bundle folder
    names it (so a restarted daemon goes on counting where the journal is), else captures counted from 1."""

    def __init__(self, sources: list[str], fail_at: list[int] | tuple = (), implausible_at: list[int] | tuple = (),
                 frame_wait_s: float = 0.0):
        if not sources:
            raise EdgeError("camera_failed", "the simulated camera has no source bundles")
        self.bundles = [read_bundle(s) for s in sources]
        self.fail_at = set(fail_at)
        self.implausible_at = set(implausible_at)
        self.frame_wait_s = frame_wait_s  # the depth frames' own time (excluded from the vision target)
        self.count = 0

    def capture(self, bundle_dir: str | os.PathLike) -> FrameBundle:
        self.count += 1
        named = re.fullmatch(r"cycle_(\d+)", Path(bundle_dir).name)
        n = int(named.group(1)) if named else self.count
        if n in self.fail_at:
            raise EdgeError("camera_failed", f"simulated camera failure at capture {n}")
        if self.frame_wait_s:
            time.sleep(self.frame_wait_s)
        src = self.bundles[(n - 1) % len(self.bundles)]
        color, truth = src.color_bgr, src.truth
        if n in self.implausible_at:
            color, truth = _without_ribs(src)
        b = FrameBundle(color_bgr=color, depth_mm=src.depth_mm, camera=src.camera, T_base_camera=src.T_base_camera,
                        meta={**src.meta, "source": "simulated cell", "capture": n},
                        raw_depth_mm=(), truth=truth)
        path = write_bundle(b, bundle_dir)
        return FrameBundle(b.color_bgr, b.depth_mm, b.camera, b.T_base_camera, b.meta, (), b.truth, str(path))

    def close(self) -> None:
        """The Camera interface's; the sources were read whole at start: nothing is held open."""


def _without_ribs(src: FrameBundle):
    """An implausible carcass: the ribs painted over with the carcass' own colour (and gone from the truth)."""
    truth = dict(src.truth or {})
    color = src.color_bgr.copy()
    ribs = truth.get("ribs")
    if ribs is not None:
        body_only = truth["body"] & ~ribs & ~truth["spine"]
        color[ribs] = np.median(color[body_only], axis=0).astype(np.uint8) if body_only.any() else 0
        truth["ribs"] = np.zeros_like(ribs)
    return color, truth

