"""The MCU adapter and link steps never wait: against a silent pty each call returns at once and the
step fails through poll; against the simulated MCU the reset completes in steps."""

from __future__ import annotations

import os
import time
import tty

import pytest

from edge.cell.mcu import Mcu, McuFault
from edge.config import CellConfig, with_overrides
from firmware_protocol.errors import McuError
from firmware_protocol.job import job_from_curves
from firmware_protocol.link import McuLink
from firmware_protocol.sim import SimProcess

ONE_CALL_S = 0.5  # a call that waited on the line would take the step's whole timeout (2-3 s)


@pytest.fixture
def silent_pty():
    """A real pty with nothing answering on the other side."""
    master, slave = os.openpty()
    tty.setraw(master)
    tty.setraw(slave)
    os.set_blocking(master, False)
    yield os.ttyname(slave)
    os.close(master)
    os.close(slave)


def drive(step, until_s: float):
    """Call ``step`` until it raises or ``until_s`` passes; the longest single call."""
    longest, end = 0.0, time.monotonic() + until_s
    while time.monotonic() < end:
        t0 = time.monotonic()
        try:
            step()
        finally:
            longest = max(longest, time.monotonic() - t0)
        time.sleep(0.005)
    return longest


def five_curves(job_id: int, points: int = 60):
    """A job of five straight curves inside the default soft limits; 60 points each run for seconds at time scale 1."""
    curves = {f"G{k}": [(400 + 150 * k + 5 * i, 300 + 3 * i, 30) for i in range(points)] for k in range(1, 6)}
    return job_from_curves(job_id, curves)


def reset_through(mcu, timeout_s: float = 5.0) -> None:
    """The operator's reset, stepped as the cell's loop steps it, until the MCU is cleared."""
    mcu.begin_reset()
    end = time.monotonic() + timeout_s
    while not mcu.reset_step():
        mcu.poll(0.0)
        assert time.monotonic() < end
        time.sleep(0.005)


def test_handshake_with_a_silent_mcu_fails_through_poll_without_waiting(silent_pty):
    link = McuLink(silent_pty, open_timeout_s=0.5)
    t0 = time.monotonic()
    link.connect()
    assert time.monotonic() - t0 < ONE_CALL_S and not link.handshake_done
    longest = 0.0
    with pytest.raises(McuError) as e:
        longest = drive(lambda: link.poll(0.0), 3.0)
    assert e.value.code == "handshake_failed"
    link.close()
    assert longest < ONE_CALL_S


def test_reset_steps_against_a_silent_mcu_each_return_at_once(silent_pty):
    mcu = Mcu(with_overrides(CellConfig(), mcu={"port": silent_pty, "clear_timeout_s": 0.5}).mcu)
    t0 = time.monotonic()
    mcu.begin_reset()
    assert time.monotonic() - t0 < ONE_CALL_S and mcu.reset_phase == "handshake"

    def step():
        mcu.poll(0.0)
        assert mcu.reset_step() is False

    with pytest.raises(McuFault) as e:
        drive(step, 5.0)
    assert e.value.code in ("link_timeout", "handshake_failed", "clear_failed")
    mcu.close()


def test_reset_in_steps_clears_a_freshly_booted_mcu_and_a_job_runs(tmp_path):
    with SimProcess(["--time-scale", "50"], exec_log=tmp_path / "exec.jsonl") as sim:
        mcu = Mcu(with_overrides(CellConfig(), mcu={"port": sim.path}).mcu)
        mcu.open()
        assert mcu.status_at_open.state == "fault" and mcu.status_at_open.fault_code == "reset"
        reset_through(mcu)
        assert mcu.status().state == "idle" and mcu.limits is not None
        prepared = mcu.prepare(five_curves(3, points=10))
        mcu.start_job(prepared)
        end = time.monotonic() + 20
        while not mcu.poll(0.0).job_done:
            assert time.monotonic() < end, mcu.status()
            time.sleep(0.005)
        assert mcu.status().segments_executed == sum(len(c.segments) for c in prepared.job.curves)
        mcu.close()


def test_stop_reaches_the_mcu_and_halts_a_running_job(tmp_path):
    """The fault path's first step: the adapter's stop() is what tells the MCU, not only the link's state."""
    from firmware_protocol.sim import read_exec_log

    log = tmp_path / "exec.jsonl"
    with SimProcess(["--time-scale", "1"], exec_log=log) as sim:
        mcu = Mcu(with_overrides(CellConfig(), mcu={"port": sim.path}).mcu)
        mcu.open()
        reset_through(mcu)
        mcu.start_job(mcu.prepare(five_curves(5)))
        end = time.monotonic() + 10
        while mcu.poll(0.0).state != "running" or not read_exec_log(log):
            assert time.monotonic() < end, mcu.status()
            time.sleep(0.005)
        mcu.stop()
        stopped_t = time.time()
        end = time.monotonic() + 2
        while mcu.poll(0.0).state == "running":
            assert time.monotonic() < end, "the MCU ran on after stop()"
            time.sleep(0.005)
        assert mcu.status().state == "stopped" and not mcu.status().job_done
        mcu.close()
    late = [r for r in read_exec_log(log) if r["wall_s"] > stopped_t + 0.5]  # braking takes what it takes
    assert late == []


def test_an_mcu_latched_by_an_earlier_host_opens_and_reports_its_fault(tmp_path):
    """A fault latched before this session (another host's watchdog) is the MCU's status at open, for the
    start-up to fault on and the operator to reset; raised from open() instead, the daemon could never start."""
    from edge.cell.startup import startup_fault

    with SimProcess(["--time-scale", "1", "--watchdog-ms", "600"], exec_log=tmp_path / "exec.jsonl") as sim:
        other = McuLink(sim.path)
        other.open()
        other.clear_fault()
        other.start_job(five_curves(9))
        end = time.monotonic() + 5
        while other.poll(0.02).state != "running":
            assert time.monotonic() < end
        other.close()  # mid-job, no STOP: the MCU's watchdog stops it and latches
        time.sleep(1.0)
        mcu = Mcu(with_overrides(CellConfig(), mcu={"port": sim.path}).mcu)
        mcu.open()
        try:
            st = mcu.status_at_open
            assert (st.state, st.fault_code) == ("fault", "watchdog")
            assert startup_fault([], st, set(), None)[1] == "mcu_running"  # a job this journal never sent
            assert startup_fault([], st, {9}, None)[1] == "mcu_fault_watchdog"  # had it been ours
            end = time.monotonic() + 0.5
            while time.monotonic() < end:
                assert mcu.poll(0.0).state == "fault"  # read, not raised
                time.sleep(0.01)
        finally:
            mcu.close()
