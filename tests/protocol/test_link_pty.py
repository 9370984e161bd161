"""McuLink against the simulated MCU over a real pty (paced at 115200 baud)."""

from __future__ import annotations

import time

import pytest

from firmware_protocol.errors import McuError
from firmware_protocol.job import CurveJob, MotionJob, Segment, job_from_curves
from firmware_protocol.link import McuLink
from firmware_protocol.sim import SimProcess, read_exec_log

from .jobs import five_curves


def five_curve_job(job_id=7, points=40):
    curves = {f"G{k}": [(400 + 150 * k + 5 * i, 300 + 3 * i + 10 * k, 30 + (i % 7)) for i in range(points)]
              for k in range(1, 6)}
    return job_from_curves(job_id, curves)


def expected_order(job):
    return [(c.curve, i) for c in job.curves for i in range(len(c.segments))]


def executed(log_path):
    return [(r["curve"], r["segment"]) for r in read_exec_log(log_path)]


def run_until(link, pred, timeout_s, step_s=0.02):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        st = link.poll(step_s)
        if pred(st):
            return st
    raise AssertionError(f"condition not met within {timeout_s} s; last {link.status}")


@pytest.fixture
def sim_factory(tmp_path):
    sims = []

    def make(*args, link_path=None):
        sim = SimProcess(list(args), exec_log=tmp_path / f"exec{len(sims)}.jsonl", link=link_path)
        sims.append(sim)
        return sim.start()

    yield make
    for sim in sims:
        sim.stop()


def open_cleared(url, **kw):
    link = McuLink(url, **kw)
    info = link.open()
    assert link.status.fault_code == "reset"          # every boot latches; the operator clears
    link.clear_fault()
    return link, info


def test_noisy_line_five_curve_job_exactly_once_in_order(sim_factory):
    sim = sim_factory("--time-scale", "50", "--corrupt", "0.01", "--drop", "0.01", "--seed", "11")
    link, _ = open_cleared(sim.path)
    job = five_curve_job()
    link.start_job(job)
    st = run_until(link, lambda s: s.job_done, 40)
    link.close()
    stderr = sim.stop()
    assert executed(sim.exec_log) == expected_order(job)      # every segment once, in order
    assert st.segments_executed == st.segments_acked == job.n_segments
    assert link.counters["frames_resent"] > 0 and link.counters["bad_lines"] > 0
    assert "corrupted_bytes" in stderr and "dropped_frames" in stderr


def short_cut_job(job_id, points=20, step_mm=2.0):
    """Five curves in a row near home, short travel and plunge: at time scale 4 the machine
    executes a 2 mm cut segment in 12.5 ms, slower than the line brings it, so the MCU's
    queue is full most of the job and the window is bounded by its free slots."""
    curves = {f"G{k + 1}": [(10 + step_mm * (points * k + i), 11.0 + k, 390.0) for i in range(points)]
              for k in range(5)}
    return job_from_curves(job_id, curves, clearance_mm=2.0, plunge_mm=2.0, plunge_feed_mm_s=40.0)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_noisy_line_at_line_speed_never_overflows_the_mcu(sim_factory, seed):
    # 115200 baud and the demo's time scale: resends while the queue is full. A NAK that
    # advances `expected` (a gap filled) must shrink the window to its `free`.
    sim = sim_factory("--time-scale", "4", "--corrupt", "0.01", "--drop", "0.01", "--seed", str(seed))
    link, _ = open_cleared(sim.path, baudrate=115200)
    jobs = [short_cut_job(job_id) for job_id in (1, 2)]
    for job in jobs:
        link.start_job(job)
        st = run_until(link, lambda s: s.job_done or s.state == "fault", 20)
        assert (st.state, st.fault_code, st.job_done) == ("idle", None, True), st
        assert st.segments_executed == st.segments_acked == job.n_segments
    link.close()
    stderr = sim.stop()
    log = read_exec_log(sim.exec_log)
    for job in jobs:                                          # every segment once, in order
        assert [(r["curve"], r["segment"]) for r in log if r["job_id"] == job.job_id] == expected_order(job)
    assert link.counters["frames_resent"] > 0 and link.counters["naks"] > 0
    assert "corrupted_bytes" in stderr and "dropped_frames" in stderr


def test_host_checks_reject_bad_jobs_before_sending(sim_factory):
    sim = sim_factory()
    link, _ = open_cleared(sim.path)
    bad = MotionJob(1, (CurveJob("G1", (Segment(float("nan"), 0, 0, 10, True),)),))
    sent = link.counters["frames_sent"]
    with pytest.raises(McuError) as err:
        link.start_job(bad)
    assert err.value.code == "job_rejected" and "finite" in err.value.message
    assert link.counters["frames_sent"] == sent
    link.close()


def slow_job(n=120):
    approach = Segment(100.0, 200.0, 50.0, 250.0, False)
    segs = [approach] + [Segment(100.0 + 2 * i, 200.0, 50.0, 20.0, True) for i in range(1, n)]
    return five_curves(MotionJob(3, (CurveJob("G1", tuple(segs)),)))


def test_stop_overtakes_a_full_buffer(sim_factory):
    sim = sim_factory("--time-scale", "4", "--spinup-ms", "0")
    link, info = open_cleared(sim.path)
    link.start_job(slow_job())
    # buffer full: the MCU holds a whole queue of segments while executing the first ones
    st = run_until(link, lambda s: s.segments_acked - s.segments_executed >= info.buffer_slots - 2, 5)
    assert st.state == "running"
    t0 = time.monotonic()
    link.stop()
    st = run_until(link, lambda s: s.state == "stopped", 2, step_s=0.002)
    latency = time.monotonic() - t0
    assert latency < info.status_period_s, latency            # at rest within one status period
    assert not st.saw_on
    n_done, pos = len(executed(sim.exec_log)), st.position_mm
    st = link.poll(0.4)
    assert st.position_mm == pos and st.state == "stopped"
    assert len(executed(sim.exec_log)) == n_done < st.segments_acked   # the queue was dropped
    short = five_curves(MotionJob(4, (CurveJob("G1", tuple(Segment(pos[0] + i, pos[1], pos[2], 100.0, False)
                                                          for i in range(3))),)))
    link.start_job(short)                                     # an explicit new start works
    assert run_until(link, lambda s: s.job_done, 5).job_done
    assert executed(sim.exec_log)[n_done:] == expected_order(short)
    link.close()


def test_host_silence_trips_the_watchdog(sim_factory):
    sim = sim_factory("--time-scale", "4", "--watchdog-ms", "500", "--spinup-ms", "0")
    link, info = open_cleared(sim.path)
    assert info.watchdog_s == pytest.approx(0.5)
    link.start_job(slow_job())
    run_until(link, lambda s: s.segments_executed >= 2, 5)
    t_silent = time.monotonic()
    time.sleep(1.0)                                           # the host hangs: nothing is sent
    with pytest.raises(McuError) as err:
        link.poll(0.2)
    assert err.value.code == "mcu_fault_watchdog"
    last = read_exec_log(sim.exec_log)[-1]
    assert last["wall_s"] - (time.time() - (time.monotonic() - t_silent)) < 0.5 + 0.15
    n_done = len(read_exec_log(sim.exec_log))
    st = link.poll(0.5)
    assert (st.state, st.fault_code, st.saw_on) == ("fault", "watchdog", False)
    assert len(read_exec_log(sim.exec_log)) == n_done         # nothing resumes by itself
    with pytest.raises(McuError) as err:
        link.start_job(slow_job())
    assert err.value.code == "mcu_fault_watchdog"
    assert link.clear_fault().state == "idle"
    link.close()


def test_mcu_reset_mid_job_is_a_fault_until_cleared(sim_factory):
    sim = sim_factory("--time-scale", "100", "--reset-at-segment", "20", "--spinup-ms", "0")
    link, info = open_cleared(sim.path)
    job = five_curve_job()
    link.start_job(job)
    with pytest.raises(McuError) as err:
        run_until(link, lambda s: s.job_done, 20)
    assert err.value.code == "mcu_reset"
    st = run_until(link, lambda s: s.boot_id != info.boot_id, 2)
    assert (st.state, st.fault_code) == ("fault", "reset")
    time.sleep(0.3)
    st = link.poll(0.3)
    assert executed(sim.exec_log) == expected_order(job)[:20]  # nothing resumed
    with pytest.raises(McuError) as err:
        link.start_job(job)
    assert err.value.code == "mcu_fault_reset"
    assert link.clear_fault().state == "idle"
    assert executed(sim.exec_log) == expected_order(job)[:20]
    link.close()


def test_axis_stall_is_reported(sim_factory):
    sim = sim_factory("--time-scale", "100", "--stall-at-segment", "5")
    link, _ = open_cleared(sim.path)
    link.start_job(five_curve_job())
    with pytest.raises(McuError) as err:
        run_until(link, lambda s: s.job_done, 20)
    assert err.value.code == "mcu_fault_stall"
    assert len(executed(sim.exec_log)) == 5
    link.close()


def test_yanked_cable_is_reported_and_the_link_reconnects(sim_factory, tmp_path):
    port = tmp_path / "mcu"
    sim = sim_factory("--time-scale", "4", "--watchdog-ms", "500", "--spinup-ms", "0",
                      link_path=port)
    link, info = open_cleared(str(port), reconnect_s=0.1)
    link.start_job(slow_job())
    run_until(link, lambda s: s.segments_executed >= 1, 5)
    sim.unplug()
    with pytest.raises(McuError) as err:
        run_until(link, lambda s: False, 3)
    assert err.value.code == "link_lost"
    assert link.poll(0.0).fault_code in ("link_lost", "watchdog")
    # the link reopens the new port by itself; the MCU stopped when the host fell silent
    # (watchdog) or, if the new HELLO came first, when a new session began mid-job
    with pytest.raises(McuError) as err:
        run_until(link, lambda s: False, 3)
    assert err.value.code in ("mcu_fault_watchdog", "mcu_fault_session")
    n_done = len(read_exec_log(sim.exec_log))
    assert link.poll(0.3).state == "fault"
    assert len(read_exec_log(sim.exec_log)) == n_done
    assert link.status.boot_id == info.boot_id                # same MCU, it did not reboot
    assert link.clear_fault().state == "idle"
    link.close()


@pytest.mark.parametrize("args, words", [
    (["--watchdog-ms", "300"], "two host heartbeats"),   # before: taken; every job then died of the watchdog
    (["--watchdog-ms", "60000"], "at most 1000 ms"),      # a lost host would leave the machine running a minute
    (["--buffer", "0"], "0 buffer slots"),               # before: taken; no frame was ever sent, no timeout
])
def test_an_info_the_host_cannot_work_with_is_refused(sim_factory, args, words):
    sim = sim_factory(*args)
    link = McuLink(sim.path)
    with pytest.raises(McuError) as err:
        link.open()
        run_until(link, lambda s: False, 2)
    assert err.value.code == "handshake_failed" and words in err.value.message
    link.close()


def test_a_reset_asked_while_the_mcu_runs_stops_it_and_says_so(sim_factory):
    """CLEAR ends in idle, which a running job also reaches by finishing: a reset over motion sends STOP
    again and tells the operator to press reset once it has stopped; it never waits the job out."""
    sim = sim_factory("--time-scale", "4", "--spinup-ms", "0")
    link, _ = open_cleared(sim.path)
    link.start_job(slow_job())
    run_until(link, lambda s: s.segments_executed >= 1, 5)
    with pytest.raises(McuError) as err:
        link.begin_clear()
    assert err.value.code == "mcu_busy"
    assert "still running: STOP sent again; press reset once it has stopped" in err.value.message
    try:
        st = run_until(link, lambda s: s.state != "running", 2)
    except McuError as exc:  # the stopped job's fault, raised by the poll that sees it
        assert exc.code.startswith("mcu_fault_"), exc.code
        st = link.poll(0.3)
    assert st.state == "stopped" and not st.saw_on
    n_done = len(read_exec_log(sim.exec_log))
    assert link.clear_fault().state == "idle"
    time.sleep(0.3)
    assert len(read_exec_log(sim.exec_log)) == n_done  # nothing of the job ran after the STOP
    link.close()
