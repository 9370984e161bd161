"""End to end: the real daemon process, real Modbus TCP on loopback, the simulated MCU on a pty.

Each scenario runs `edge run` against the simulated plant (edge.cell.simulation) and checks:
the saw stopped when it had to (the MCU's execution log), the fault code (the journal),
no cut without a reset, and a complete journal.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from edge.cell.journal import Journal
from edge.cell.simulation import FaultSpec, Simulation, summarize
from edge.config import CellConfig, with_overrides

from firmware_protocol.sim import read_exec_log

STOP_LATENCY_S = 0.15  # one tick (20 ms) + the plant's step + Modbus + the STOP frame, with margin on 2 busy cores
ALL_STATES = ["fixture_check", "capture", "plan", "cut_G1", "cut_G2", "cut_G3", "cut_G4", "cut_G5", "push_out"]


def fast_config(**simulate) -> CellConfig:
    return with_overrides(CellConfig(), simulate={"time_scale": 100.0, "mcu_baud": 460800, **simulate},
                          planner={"save_overlay": True})


def run(tmp_path: Path, cycles: int, faults: str = "", **simulate):
    sim = Simulation(fast_config(**simulate), tmp_path / "sim", FaultSpec.parse(faults), seed=1)
    obs = sim.run(cycles)
    assert obs.stuck is None, f"{obs.stuck}; daemon log: {sim.daemon_log.read_text()[-3000:]}"
    return sim, obs, summarize(sim, cycles)


def journal_rows(sim):
    from edge.cell.journal import Journal
    j = Journal(sim.cfg.journal_path)
    rows = [{**r, "events": [s for _, s in j.events(r["id"])], "acks": j.acks(r["id"])} for r in j.cycles()]
    faults = j.faults()
    j.close()
    return rows, faults


def check_journal_complete(sim):
    rows, _ = journal_rows(sim)
    for r in rows:
        assert r["events"][0] == "fixture_check"
        if r["outcome"] == "completed":
            assert r["events"] == ALL_STATES
            assert Path(r["bundle_path"]).is_dir() and (Path(r["bundle_path"]) / "color.png").exists()
            plan = json.loads(r["plan_json"])
            assert plan["ok"] and set(plan["curves"]) == {"G1", "G2", "G3", "G4", "G5"}
            job = json.loads(r["job_json"])
            assert job["job_id"] == r["id"] and [c["curve"] for c in job["curves"]] == ["G1", "G2", "G3", "G4", "G5"]
            assert [a[1] for a in r["acks"]] == ["G1", "G2", "G3", "G4", "G5"]
            assert r["acks"][-1][3] == sum(len(c["segments"]) for c in job["curves"])  # executed = sent
            assert json.loads(r["timing_json"])["vision_total"] > 0
            assert r["ended_at"] and not r["fault_code"]
        else:
            assert r["outcome"] in ("faulted", "interrupted") and r["ended_at"]
            if r["outcome"] == "faulted":
                assert r["fault_code"] and r["events"][-1] == "fault"
    return rows


def executed(sim):
    return read_exec_log(sim.exec_log)


def check_no_cut_without_reset(sim, obs, fault_t: float):
    """After a fault, the MCU executes nothing new until the operator pressed reset."""
    resets = [t for t in obs.resets if t > fault_t]
    assert resets, "no reset was pressed after the fault"
    first_reset = resets[0]
    moved = [r for r in executed(sim) if fault_t + STOP_LATENCY_S < r["wall_s"] < first_reset]
    assert moved == [], f"{len(moved)} segments executed between the fault and the reset"


def injected_at(obs, fault: str) -> float:
    return next(t for t, f, _ in obs.injected if f == fault)


def cycle_faults(summary):
    return [(f["cycle"], f["code"]) for f in summary["faults"] if f["cycle"] is not None]


def test_clean_cycles(tmp_path):
    sim, obs, s = run(tmp_path, 3)
    assert (s["cycles_completed"], s["cycles_faulted"]) == (3, 0)
    assert cycle_faults(s) == []
    # the only fault outside a cycle: the MCU boots latched, the operator's first reset unlocks it
    assert [f["code"] for f in s["faults"]] == ["mcu_fault_reset"]
    assert s["segments_executed"] == s["segments_sent"] > 0 and s["segments_duplicated"] == 0
    assert s["segments_of_unjournalled_jobs"] == 0
    assert set(s["state_ms"]) == set(ALL_STATES)
    check_journal_complete(sim)
    overlays = sorted((sim.out / "state" / "bundles").glob("*_overlay.png"))
    assert len(overlays) == 3


def test_estop_during_G3_stops_the_saw(tmp_path):
    sim, obs, s = run(tmp_path, 2, "estop@G3")
    assert cycle_faults(s) == [(1, "estop")]
    assert (s["cycles_completed"], s["cycles_faulted"]) == (1, 1)
    t = injected_at(obs, "estop")
    job1 = [r for r in executed(sim) if r["job_id"] == 1]
    assert job1 and max(r["wall_s"] for r in job1) < t + STOP_LATENCY_S  # stopped at once
    assert {r["curve"] for r in job1} <= {"G1", "G2", "G3"}
    rows = check_journal_complete(sim)
    assert rows[0]["events"][-2:] == ["cut_G3", "fault"]
    check_no_cut_without_reset(sim, obs, t)


def test_guard_opened_during_push_out(tmp_path):
    sim, obs, s = run(tmp_path, 2, "guard@push_out")
    assert cycle_faults(s) == [(1, "guard_open")]
    rows = check_journal_complete(sim)
    assert rows[0]["events"][-2:] == ["push_out", "fault"]
    check_no_cut_without_reset(sim, obs, injected_at(obs, "guard"))
    assert rows[1]["outcome"] == "completed"


def test_modbus_server_killed_and_restarted(tmp_path):
    sim, obs, s = run(tmp_path, 2, "modbus-restart@capture")
    assert cycle_faults(s)[0] in ((1, "modbus_lost"), (1, "modbus_heartbeat"))
    rows = check_journal_complete(sim)
    assert rows[0]["job_json"] is None  # never got as far as a job
    assert not [r for r in executed(sim) if r["job_id"] == 1]
    check_no_cut_without_reset(sim, obs, injected_at(obs, "modbus-restart"))
    assert rows[1]["outcome"] == "completed"


def test_mcu_reset_during_G2(tmp_path):
    sim, obs, s = run(tmp_path, 2, "mcu-reset@G2")
    code = cycle_faults(s)[0]
    assert code[0] == 1 and code[1] in ("mcu_reset", "mcu_fault_reset")
    rows = check_journal_complete(sim)
    assert rows[0]["events"][-2:] == ["cut_G2", "fault"]
    job1 = [r for r in executed(sim) if r["job_id"] == 1]
    assert {r["curve"] for r in job1} <= {"G1", "G2"}
    fault_t = next(f["t"] for f in journal_rows(sim)[1] if f["cycle_id"] == 1)
    check_no_cut_without_reset(sim, obs, fault_t)
    assert rows[1]["outcome"] == "completed"


def test_camera_failure(tmp_path):
    sim, obs, s = run(tmp_path, 2, "camera-fail@1")
    assert cycle_faults(s) == [(1, "camera_failed")]
    rows = check_journal_complete(sim)
    assert rows[0]["events"][-2:] == ["capture", "fault"] and rows[0]["job_json"] is None
    assert not [r for r in executed(sim) if r["job_id"] == 1]
    assert rows[1]["outcome"] == "completed"


def test_a_camera_failure_keeps_its_cycle_number_across_a_daemon_restart(tmp_path):
    """camera-fail@N names a cycle: the daemon killed in fault and started again still fails cycle 2."""
    sim, obs, s = run(tmp_path, 2, "estop@G3,kill@fault,camera-fail@2")
    assert (2, "camera_failed") in cycle_faults(s)  # before: the restarted daemon counted captures from 1
    assert "unreset_fault" in [f["code"] for f in s["faults"]]  # it did start again, in fault


def test_implausible_carcass_is_never_cut(tmp_path):
    sim, obs, s = run(tmp_path, 2, "implausible@1")
    (cycle, code), = cycle_faults(s)
    assert cycle == 1 and code in ("region_missing", "region_too_small")
    rows = check_journal_complete(sim)
    assert rows[0]["events"][-2:] == ["plan", "fault"] and rows[0]["job_json"] is None
    assert json.loads(rows[0]["plan_json"])["ok"] is False  # the refused plan is journalled
    assert not [r for r in executed(sim) if r["job_id"] == 1]
    assert rows[1]["outcome"] == "completed"


def test_start_pressed_while_in_fault_does_nothing(tmp_path):
    sim, obs, s = run(tmp_path, 2, "guard@capture,start-in-fault")
    assert cycle_faults(s) == [(1, "guard_open")]
    assert obs.starts_in_fault
    rows = check_journal_complete(sim)
    assert len(rows) == 2  # the start pressed in fault opened no cycle
    for t in obs.starts_in_fault:
        later_resets = [r for r in obs.resets if r > t]
        assert not [r for r in rows if t < r["started_at"] < later_resets[0]]
    check_no_cut_without_reset(sim, obs, injected_at(obs, "guard"))


def test_kill_9_during_a_cut_then_restart_starts_in_fault(tmp_path):
    sim, obs, s = run(tmp_path, 2, "kill@G2")
    assert (1, "unfinished_cycle") in cycle_faults(s)
    rows = check_journal_complete(sim)
    assert rows[0]["outcome"] == "interrupted" and rows[0]["cut_started_at"]
    kill_t = obs.kills[0]
    # the host fell silent: the MCU's own watchdog (1 s) stops it; nothing of job 1 after that
    assert not [r for r in executed(sim) if r["job_id"] == 1 and r["wall_s"] > kill_t + 1.0 + STOP_LATENCY_S]
    restarted_t = next(f["t"] for f in journal_rows(sim)[1] if f["code"] == "unfinished_cycle")
    assert restarted_t > kill_t
    check_no_cut_without_reset(sim, obs, restarted_t)  # the new daemon STOPs the MCU as it starts
    assert rows[1]["outcome"] == "completed"


@pytest.mark.parametrize("stop", ["kill", "sigterm"])
def test_a_daemon_stopped_in_fault_starts_in_fault_again(tmp_path, stop):
    # the guard opens mid-cut; while the cell waits for its reset the daemon dies (or is stopped):
    # the MCU sits stopped, not latched, so only the journal remembers that no reset came
    sim, obs, s = run(tmp_path, 2, f"guard@G2,{stop}@fault")
    assert (1, "guard_open") in cycle_faults(s)
    stop_t = obs.kills[0]
    f = fault_record(sim, "unreset_fault")
    assert f["t"] > stop_t and f["cycle_id"] == 1 and "guard_open" in f["message"]
    seen = [st for t, st in obs.states if t > stop_t and st != "starting"]
    assert seen[0] == "fault"  # never idle (nor awaiting the boot reset) before the operator's reset
    check_no_cut_without_reset(sim, obs, f["t"])
    rows = check_journal_complete(sim)
    assert rows[0]["outcome"] == "faulted" and rows[1]["outcome"] == "completed"


def test_kill_and_sigterm_may_wait_for_the_fault_state_and_nothing_else_may():
    assert FaultSpec.parse("kill@fault,sigterm@fault").at_state == {"kill": "fault", "sigterm": "fault"}
    from edge.cell.simulation import SpecError
    with pytest.raises(SpecError):
        FaultSpec.parse("estop@fault")


@pytest.mark.parametrize("spec, words", [
    ("estop@G1,estop@G4", "given twice"),  # before: only the G4 one injected, without a word
    ("mcu-reset@G1,mcu-reset@G3", "given twice"),
    ("serial-corrupt=0.1,serial-corrupt=0.2", "given twice"),
    ("guard@idle", "no interlock of idle"),  # before: accepted, and the run stuck waiting for a cycle
])
def test_a_fault_that_would_not_be_injected_as_written_is_refused(spec, words):
    from edge.cell.simulation import SpecError
    with pytest.raises(SpecError, match=words):
        FaultSpec.parse(spec)
    assert FaultSpec.parse("camera-fail@1,camera-fail@3").camera_fail == [1, 3]  # those name cycles: each counts


def test_an_mcu_fault_lands_in_its_curve_even_when_the_first_cycle_cut_nothing(tmp_path):
    """The MCU is told the curve, not a segment number counted on the first sample's plan: with cycle 1's
    capture failed, cycle 2 (the second sample, other curve lengths) is the first to cut (before: mcu-reset@G5
    asked for segment 907 of a 756-segment job and never fired)."""
    sim, obs, summary = run(tmp_path, 2, "camera-fail@1,mcu-idle@G3")
    codes = [(f["cycle"], f["code"]) for f in summary["faults"]]
    assert (1, "camera_failed") in codes and (2, "cut_stalled") in codes, codes
    last_run = read_exec_log(sim.exec_log)
    job2 = [e for e in last_run if e["job_id"] == 2]
    assert job2 and job2[-1]["curve"] == "G3"  # stopped inside G3 (before: in G4)


def test_push_rod_that_never_arrives_is_a_fault(tmp_path):
    cfg = with_overrides(fast_config(), cell={"push_out_timeout_s": 0.5})
    sim = Simulation(cfg, tmp_path / "sim", FaultSpec.parse("rod-stuck@push_out"), seed=1)
    obs = sim.run(2)
    assert obs.stuck is None, obs.stuck
    s = summarize(sim, 2)
    assert cycle_faults(s) == [(1, "push_rod_timeout")]
    rows = check_journal_complete(sim)
    assert rows[0]["events"][-2:] == ["push_out", "fault"] and rows[1]["outcome"] == "completed"


def test_systemd_notify_ready_status_and_watchdog(tmp_path):
    import socket
    import threading
    path = str(tmp_path / "notify.sock")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(path)
    sock.settimeout(0.2)
    got: list[tuple[float, str]] = []
    done = threading.Event()

    def listen():
        import time
        while not done.is_set():
            try:
                got.append((time.time(), sock.recv(4096).decode()))
            except socket.timeout:
                continue

    t = threading.Thread(target=listen, daemon=True)
    t.start()
    sim = Simulation(fast_config(), tmp_path / "sim", FaultSpec(), seed=1,
                     daemon_env={"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "1000000"})
    obs = sim.run(1)
    done.set()
    t.join(1)
    sock.close()
    assert obs.stuck is None
    msgs = [m for _, m in got]
    ready = next(i for i, m in enumerate(msgs) if "READY=1" in m)
    assert "STATUS=fault" in msgs[ready]  # the MCU boots latched: ready, and honest about it
    statuses = [line[7:] for m in msgs for line in m.splitlines() if line.startswith("STATUS=")]
    for state in ("idle", "capture", "cut_G1", "cut_G5", "push_out"):
        assert any(st.startswith(state) for st in statuses), state
    pings = [t for t, m in got if m == "WATCHDOG=1"]
    # pinged every WATCHDOG_USEC/2; a gap as long as WATCHDOG_USEC itself would get the service killed
    assert len(pings) >= 4 and max(b - a for a, b in zip(pings, pings[1:])) < 1.0
    assert "STOPPING=1" in msgs[-1]


# ---------------------------------------------------------------- faults of the cell's own parts


def fault_record(sim, code):
    return next(f for f in journal_rows(sim)[1] if f["code"] == code)


def check_saw_stopped(sim, job_id: int, fault_t: float):
    late = [r for r in executed(sim) if r["job_id"] == job_id and r["wall_s"] > fault_t + STOP_LATENCY_S]
    assert late == [], f"{len(late)} segments of job {job_id} executed after the fault"


def fault_scenario(tmp_path, faults: str, code: str, job_id: int = 1):
    """Run two cycles with ``faults``; check what every fault of the cell's own parts must give: no daemon
    crash, the fault code, the saw stopped at it, a complete journal, no cut without a reset."""
    sim, obs, s = run(tmp_path, 2, faults)
    assert s["daemon_crashes"] == 0
    assert cycle_faults(s) == [(job_id, code)]
    f = fault_record(sim, code)
    check_saw_stopped(sim, job_id, f["t"])
    rows = check_journal_complete(sim)
    check_no_cut_without_reset(sim, obs, f["t"])
    assert rows[-1]["outcome"] == "completed"
    return f, rows


def test_journal_that_cannot_be_written_faults_the_cell_and_loses_nothing(tmp_path):
    f, rows = fault_scenario(tmp_path, "journal-fail@G2", "journal_failed")
    assert "locked" in f["message"]
    # every write queued while it was locked landed, in order; the lock is taken as the cell enters
    # G2, and the first write to fail (after SQLite's busy wait) may be a later curve's
    assert rows[0]["events"][-1] == "fault" and rows[0]["events"][-2] in ALL_STATES[4:8]


def test_disk_full_during_a_cut_is_journal_failed(tmp_path):
    f, rows = fault_scenario(tmp_path, "disk-full@G3", "journal_failed")
    assert "disk full" in f["message"] and rows[0]["events"][-1] == "fault"


def test_disk_low_before_a_cycle_refuses_it(tmp_path):
    sim, obs, s = run(tmp_path, 2, "disk-full@idle")
    assert s["daemon_crashes"] == 0
    low = [f for f in s["faults"] if f["code"] == "disk_low"]
    assert low and low[0]["cycle"] is None  # refused before a cycle was opened
    rows = check_journal_complete(sim)
    assert [r["outcome"] for r in rows] == ["completed"]  # the refused start opened no cycle; the next one ran
    check_no_cut_without_reset(sim, obs, fault_record(sim, "disk_low")["t"])


def test_mcu_that_goes_idle_mid_job_is_cut_stalled(tmp_path):
    f, rows = fault_scenario(tmp_path, "mcu-idle@G2", "cut_stalled")
    assert rows[0]["events"][-2:] == ["cut_G2", "fault"]


def test_mcu_that_falls_silent_mid_job_is_stopped(tmp_path):
    # it still hears the host: the STOP reaches it
    f, rows = fault_scenario(tmp_path, "mcu-silent@G3", "link_timeout")
    assert rows[0]["events"][-2:] == ["cut_G3", "fault"]


def test_sigterm_during_a_cut_stops_the_saw_and_restarts_in_fault(tmp_path):
    sim, obs, s = run(tmp_path, 2, "sigterm@G2")
    assert s["daemon_crashes"] == 0  # a clean exit 0, and the restart
    assert (1, "unfinished_cycle") in cycle_faults(s)
    check_saw_stopped(sim, 1, obs.kills[0])  # the daemon's exit sends STOP
    rows = check_journal_complete(sim)
    assert rows[0]["outcome"] == "interrupted" and rows[0]["cut_started_at"]
    check_no_cut_without_reset(sim, obs, fault_record(sim, "unfinished_cycle")["t"])
    assert rows[1]["outcome"] == "completed"


def test_sighup_stops_the_daemon_as_sigterm_does(tmp_path):
    """A trial run in a terminal that closes: outputs safe and a clean exit, not a kill leaving 'ready' lit."""
    import signal

    from .helpers import wait_for

    sim = Simulation(fast_config(), tmp_path / "sim", FaultSpec.parse(""), seed=1)
    sim.start()
    try:
        sim._recover()  # the operator's first reset: idle, green, cell ready
        wait_for(lambda: sim.plant.outputs.get("cell_ready"), 10, what="cell ready on the line")
        sim.daemon.send_signal(signal.SIGHUP)
        assert sim.daemon.wait(20) == 0  # before: killed by the signal (-1), no shutdown
        wait_for(lambda: sim.plant.outputs.get("light_red") and not sim.plant.outputs.get("cell_ready"), 5,
                 what="the safe outputs written at exit")
        text = sim.daemon_log.read_text()
        assert "loop_stats" in text
        lines = [json.loads(line) for line in text.splitlines() if line.startswith("{")]
        assert lines and {line.get("cell") for line in lines} == {sim.cfg.cell.name}  # every line names its cell
    finally:
        sim.stop()


def test_sigterm_while_a_capture_runs_is_a_clean_exit(tmp_path):
    """systemctl restart mid-capture: the capture in hand finishes, then exit 0 (before: SIGABRT, -6)."""
    import signal

    from .helpers import wait_for

    sim = Simulation(fast_config(), tmp_path / "sim", FaultSpec.parse(""), seed=1)
    sim.start()
    try:
        sim._recover()
        wait_for(lambda: sim.plant.outputs.get("cell_ready"), 10, what="cell ready on the line")
        for _ in range(3):
            sim.plant.clamp(True)
            sim.plant.press("start")
            sim._wait(lambda s: s in ("capture", "plan", "fault"), 10, "capture")
            sim.daemon.send_signal(signal.SIGTERM)
            assert sim.daemon.wait(20) == 0
            assert "terminate called" not in sim.daemon_log.read_text()
            sim._start_daemon()
            sim._wait(lambda s: s in ("idle", "fault", "awaiting_reset"), 30, "up")
            sim.plant.clamp(False)
            sim._recover()
    finally:
        sim.stop()


def test_a_daemon_stopped_before_any_cut_comes_back_idle_and_the_run_goes_on(tmp_path):
    """sigterm@capture: no cut had begun, so no fault; the simulation's operator starts the next cycle."""
    sim, obs, s = run(tmp_path, 2, "sigterm@capture")
    assert obs.stuck is None, obs.stuck  # before: waited cycle_timeout_s for an end that never came
    assert s["daemon_crashes"] == 0 and s["cycles_completed"] >= 1


def test_a_journal_moved_aside_starts_past_the_bundles_on_disk(tmp_path):
    """FAULTS.md's way out of journal_unusable is a new journal beside the old bundles: its cycles must not
    reuse their ids (before: cycle 1's capture found cycle_000001 taken and faulted camera_failed)."""
    sim, obs, summary = run(tmp_path, 1)
    journal = sim.cfg.journal_path
    for suffix in ("", "-wal", "-shm"):
        p = Path(str(journal) + suffix)
        if p.exists():
            p.rename(str(p) + ".aside")
    sim2 = Simulation(fast_config(), tmp_path / "sim", FaultSpec.parse(""), seed=1)
    obs2 = sim2.run(1)
    assert obs2.stuck is None, sim2.daemon_log.read_text()[-3000:]
    j = Journal(sim2.cfg.journal_path)
    try:
        rows = j.cycles()
    finally:
        j.close()
    assert [(r["outcome"], r["fault_code"]) for r in rows] == [("completed", None)]
    assert rows[0]["id"] > 1
