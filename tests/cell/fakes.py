"""Fakes of the cell's devices for unit tests of its fault paths (the e2e tests use the real ones).

Each honours the interface the cell uses (edge/cell/cell.py ``Devices``) and
records what was done to it in one shared ``events`` list, so a test can
check the order: STOP before the state change before the journal.
"""

from __future__ import annotations

from concurrent.futures import Future
from dataclasses import dataclass, replace

from edge.cell.cell import Cell, Devices
from edge.cell.interlocks import IoState, Outputs
from edge.cell.jobtypes import CurveJob, MotionJob, Segment
from edge.config import CellConfig, with_overrides
from edge.errors import EdgeError
from firmware_protocol.link import McuStatus


class Clock:
    def __init__(self):
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


SAFE_IO = IoState(estop_ok=True, guard_closed=True, fixture_clamped=True, push_rod_retracted=True)


class FakeInterlocks:
    def __init__(self, events: list):
        self.events = events
        self.io = SAFE_IO
        self.error: EdgeError | None = None
        self.outputs = Outputs()
        self.connected = True

    def poll(self) -> IoState:
        if self.error:
            raise self.error
        io, self.io = self.io, replace(self.io, start_pressed=False, reset_pressed=False)
        return io

    def press(self, button: str) -> None:
        self.io = replace(self.io, **{f"{button}_pressed": True})

    def set(self, **values: bool) -> None:
        """What the next poll reads, e.g. ``set(guard_closed=False)``."""
        self.io = replace(self.io, **values)

    def set_outputs(self, out: Outputs) -> None:
        self.outputs = out

    def forget_press(self, button: str) -> None:
        self.io = replace(self.io, **{f"{button}_pressed": False})

    def safe_off(self) -> None:
        self.events.append("outputs_safe")
        self.outputs = Outputs(light_red=True, cell_fault=True)


def status(state="idle", job_id=0, curve=None, done=False, executed=0, fault=None) -> McuStatus:
    return McuStatus(state, curve, None, (0.0, 0.0, 0.0), False, fault, executed, executed, done, job_id, "B")


class FakeMcu:
    def __init__(self, events: list):
        self.events = events
        self.is_open = True
        self.st = status()
        self.limits = None
        self.axis_speeds_mm_s = None
        self.jobs = []
        self.reset_result: bool | EdgeError = True
        self.reset_phase = ""
        self.polls = 0  # each poll is where the real link streams more of the job

    @property
    def connected(self) -> bool:
        return self.is_open

    def poll(self, timeout_s: float) -> McuStatus:
        assert timeout_s == 0.0, "a tick never waits on the serial line"
        self.polls += 1
        return self.st

    def stop(self) -> None:
        self.events.append("stop")

    def prepare(self, job):
        return job

    def start_job(self, job) -> None:
        self.events.append("job_sent")  # so a test sees it against the journal's write-ahead commit
        self.jobs.append(job)

    def close(self) -> None:
        self.is_open = False

    def begin_reset(self) -> None:
        self.reset_phase = "handshake"

    def reset_step(self) -> bool:
        if isinstance(self.reset_result, EdgeError):
            raise self.reset_result
        return self.reset_result


@dataclass
class FakeVision:
    events: list
    result_value: object = None
    error: Exception | None = None
    finished: bool = False

    def start_capture(self, cycle_id):
        self.events.append(("capture", cycle_id))

    def start_plan(self, bundle, cycle_id, limits, prepare, start_mm=None):
        self.events.append(("plan", cycle_id))
        self.start_mm = start_mm

    def done(self):
        return self.finished

    def result(self):
        if self.error:
            raise self.error
        return self.result_value

    def cancel(self):
        self.events.append("vision_cancelled")

    def write_overlay(self, vision, cycle_id):
        pass


class FakeJournal:
    """The JournalWriter's interface; writes recorded, or failing like a full disk."""

    def __init__(self, events: list):
        self.events = events
        self.error: str | None = None
        self.lag: str | None = None  # what behind() adds to error: a write waiting, not yet failed
        self.raise_on_fault = False
        self.hold_jobs = False  # job(): a commit left pending (the writer's fsync still waiting) until released
        self.held: list[Future] = []
        self.rows: list[tuple] = []

    def behind(self, limit_s: float) -> str | None:
        return self.error or self.lag

    def _write(self, *row) -> Future:
        self.events.append(("journal",) + row)
        self.rows.append(row)
        fut: Future = Future()
        fut.set_result(None)
        return fut

    def begin_cycle(self, cycle_id, state):
        return self._write("begin", cycle_id, state)

    def state(self, cycle_id, state):
        return self._write("state", cycle_id, state)

    def bundle(self, cycle_id, path):
        return self._write("bundle", cycle_id)

    def plan(self, cycle_id, plan):
        return self._write("plan", cycle_id)

    def job(self, cycle_id, job_json, plan_json=None):
        if not self.hold_jobs:
            return self._write("job", cycle_id)
        self.events.append(("journal", "job", cycle_id))
        self.rows.append(("job", cycle_id))
        fut: Future = Future()
        self.held.append(fut)
        return fut

    def timing(self, cycle_id, timing):
        return self._write("timing", cycle_id)

    def ack(self, cycle_id, curve, acked, executed):
        return self._write("ack", cycle_id, curve)

    def complete(self, cycle_id):
        return self._write("complete", cycle_id)

    def reset(self, fault_code):
        return self._write("reset", fault_code)

    def forget_old_json(self, keep_cycles):
        return self._write("forget_old_json", keep_cycles)

    def fault(self, cycle_id, state, code, message):
        if self.raise_on_fault:
            raise OSError(28, "No space left on device")
        return self._write("fault", cycle_id, state, code)


class FakeVolume:
    def __init__(self, free_mb: float = 1e6):
        self.free = free_mb

    def free_mb(self) -> float:
        return self.free


class NullStatus:
    def __init__(self, events: list):
        self.events = events

    def publish(self, cell, force=False, tick=False):
        if force:
            self.events.append(("published", cell.state))


# ------------------------------------------------------------ a cell wired to the fakes

def make_cell(initial="idle", **cfg):
    events: list = []
    clock = Clock()
    dev = Devices(FakeInterlocks(events), FakeMcu(events), FakeVision(events), FakeJournal(events),
                  FakeVolume(), NullStatus(events))
    c = with_overrides(CellConfig(), **cfg) if cfg else CellConfig()
    cell = Cell(c, dev, initial=initial, clock=clock)
    return cell, dev, events, clock


def reset_through(cell, dev) -> None:
    """The operator's reset, and the two ticks that take the cell through resetting to idle."""
    dev.interlocks.press("reset")
    cell.tick()
    cell.tick()


JOB = MotionJob(7, tuple(CurveJob(g, (Segment(0, 0, 100, 100, False), Segment(100, 0, 100, 100, True),
                                      Segment(200, 0, 100, 100, False))) for g in ("G1", "G2", "G3", "G4", "G5")))


def into_cut(cell, dev, events):
    """Through start, fixture check, capture and plan with the fakes, into cut_G1."""
    dev.interlocks.press("start")
    cell.tick()
    assert cell.state == "fixture_check"
    cell.tick()
    assert cell.state == "capture"
    dev.vision.finished, dev.vision.result_value = True, type("B", (), {"path": "/b"})()
    cell.tick()
    assert cell.state == "plan"
    vision = type("V", (), {"job": JOB, "job_text": "{}", "plan_text": "{}", "timing_ms": {}, "prepared": JOB, "overlay": None})()
    dev.vision.result_value = vision
    cell.tick()  # the job's write-ahead commit
    cell.tick()  # committed: sent
    assert cell.state == "cut_G1" and dev.mcu.jobs == [JOB]
    assert events.index(("journal", "job", cell.cycle_id)) < events.index("job_sent")  # write-ahead


def plan_result(dev):
    dev.vision.finished = True
    dev.vision.result_value = type("V", (), {"job": JOB, "job_text": "{}", "plan_text": "{}", "timing_ms": {},
                                             "prepared": JOB, "overlay": None})()
