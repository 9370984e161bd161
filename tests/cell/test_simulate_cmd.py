"""`edge simulate`'s command line refuses what would give a wrong summary."""

from __future__ import annotations

import subprocess
import sys


def edge(*args):
    return subprocess.run([sys.executable, "-m", "edge", "simulate", *args], capture_output=True, text=True, timeout=60)


def test_an_out_folder_holding_a_previous_run_is_refused(tmp_path):
    (tmp_path / "daemon.log").write_text("an earlier run\n")
    r = edge("--cycles", "1", "--out", str(tmp_path))
    assert r.returncode == 2 and "already holds a run" in r.stderr
    assert (tmp_path / "daemon.log").read_text() == "an earlier run\n"  # nothing lost


def test_bad_cycle_count_and_fault_spec_are_refused(tmp_path):
    assert edge("--cycles", "0", "--out", str(tmp_path / "a")).returncode == 2
    r = edge("--cycles", "1", "--faults", "meteor@G9", "--out", str(tmp_path / "b"))
    assert r.returncode == 2 and "--faults" in r.stderr


def _summary(**over):
    return {"cycles_requested": 1, "time_scale": 4.0, "cycles_completed": 1, "cycles_faulted": 0,
            "faults": [{"cycle": None, "code": "mcu_fault_reset"}, {"cycle": 1, "code": "estop"}],
            "state_ms": {"capture": 120.0, "cut_G1": 2500.0}, "segments_sent": 10, "segments_executed": 10,
            "segments_duplicated": 0, "segments_missing_in_completed_cycles": 0, "segments_of_unjournalled_jobs": 0, "tick_ms": {"p50": 1.2, "p99": 8.0, "max": 40.4, "ticks": 2500},
            "tick_cpu_ms": {"p50": 0.7, "p99": 1.2, "max": 2.5, "ticks": 2500}, "daemon_crashes": 0, **over}


def test_the_table_says_what_its_milliseconds_are():
    from edge.cell.simulate_cmd import table
    text = table(_summary(time_scale=8.0), [300.0])
    assert "wall-clock ms at time scale 8:" in text and "8x faster than real" in text
    assert "vision at real speed" in text


def test_a_fault_outside_any_cycle_is_printed_as_such():
    from edge.cell.simulate_cmd import table
    lines = table(_summary(), []).splitlines()
    assert "fault: outside any cycle: mcu_fault_reset" in lines and "fault: cycle 1: estop" in lines
    assert not any("None" in line for line in lines)


def test_the_default_scenes_are_the_repositorys_samples():
    from edge.bundle import SPEC_SAMPLES_DIR
    from edge.cell.simulation import default_sources
    assert default_sources() == [str(SPEC_SAMPLES_DIR / f"sample_{n}") for n in (1, 2, 3)]


def test_the_table_gives_the_loops_ticks_and_the_crashes():
    from edge.cell.simulate_cmd import table
    text = table(_summary(daemon_crashes=2), [])
    assert "tick_ms p50 1.2, p99 8.0, max 40.4 over 2500 ticks" in text and "daemon_crashes 2" in text


def test_bad_arguments_are_refused_before_the_cell_starts(tmp_path, sample_bundles):
    (tmp_path / "a_file").write_text("x")
    bare = tmp_path / "bare"  # a bundle without truth/
    import shutil
    shutil.copytree(sample_bundles[0], bare, ignore=shutil.ignore_patterns("truth"))
    cases = [
        (["--sources", str(tmp_path / "nowhere")], "not a bundle"),          # before: a traceback, orphans
        (["--time-scale", "-1"], "time_scale"),                            # before: the same
        (["--time-scale", "0"], "time_scale"),                             # before: ignored (4 used)
        (["--json", str(tmp_path)], "--json"),                             # before: a traceback after the run
        (["--out", str(tmp_path / "a_file")], "is a file"),
        (["--sources", str(bare)], "no truth/"),                           # --segmenter truth plans from them
        (["--segmenter", "model", "--sources", str(bare), "--faults", "mcu-reset@G2"], "no truth/"),
    ]
    for k, (args, words) in enumerate(cases):
        out = ["--out", str(tmp_path / f"run{k}")] if "--out" not in args else []
        r = edge("--cycles", "1", *out, *args)
        assert r.returncode == 2 and words in r.stderr and "Traceback" not in r.stderr, (args, r.stderr[-500:])


def test_a_daemon_that_never_comes_up_leaves_no_simulated_mcu_behind(tmp_path, sample_bundles):
    """The simulation stops what it started whatever start() met (before: the MCU and plant ran on, orphaned)."""
    from edge.cell.simulation import FaultSpec, Simulation
    from edge.config import CellConfig, with_overrides

    cfg = with_overrides(CellConfig(), simulate={"time_scale": 100.0})
    sim = Simulation(cfg, tmp_path / "sim", FaultSpec.parse(""), sources=[str(tmp_path / "nowhere")], seed=1)
    obs = sim.run(1)
    assert obs.stuck or obs.crashes  # the daemon refused its camera (exit 78) again and again
    assert sim.mcu is not None and sim.mcu.proc is None  # stopped (before: still running)


def test_the_summary_counts_segments_over_the_jobs_the_journal_still_holds(tmp_path):
    """Past journal.keep_cycles the oldest jobs' JSON is gone: their executed segments must not be
    counted against no sent ones (sent 3, executed 5 would read as segments run twice)."""
    import json
    from types import SimpleNamespace

    from edge.cell.journal import Journal
    from edge.cell.simulation import FaultSpec, summarize
    from edge.config import CellConfig, with_overrides

    cfg = with_overrides(CellConfig(), journal={"path": str(tmp_path / "j.sqlite")})
    j = Journal(cfg.journal_path)
    for _ in range(2):
        c = j.begin_cycle("fixture_check")
        j.job(c, {"job_id": c, "curves": [{"curve": "G1", "segments": [[0, 0, 0]] * (c + 1)}]})
        j.state(c, "cut_G1")
        j.complete(c)
    j.forget_old_json(1)
    c = j.begin_cycle("fixture_check")  # its job committed, then a fault in plan: never sent to the MCU
    j.job(c, {"job_id": c, "curves": [{"curve": "G1", "segments": [[0, 0, 0]] * 9}]})
    j.fault(c, "plan", "journal_failed", "the journal cannot be written")
    j.close()
    log = tmp_path / "exec.jsonl"
    log.write_text("".join(json.dumps({"job_id": job, "curve": "G1", "segment": k}) + "\n"
                           for job, n in ((1, 2), (2, 3)) for k in range(n)))
    sim = SimpleNamespace(cfg=cfg, exec_log=log, daemon_log=tmp_path / "none.log", obs=SimpleNamespace(crashes=[]),
                          faults=FaultSpec())
    s = summarize(sim, 2)
    assert (s["segments_sent"], s["segments_executed"], s["segments_duplicated"]) == (3, 3, 0)
    # a segment run twice in a job whose JSON is gone, and motion of a job the journal never recorded, still show
    with log.open("a") as f:
        f.write(json.dumps({"job_id": 1, "curve": "G1", "segment": 1}) + "\n")
        f.write(json.dumps({"job_id": 77, "curve": "G1", "segment": 0}) + "\n")
    s = summarize(sim, 2)
    assert (s["segments_executed"], s["segments_duplicated"], s["segments_of_unjournalled_jobs"]) == (3, 1, 1)
    # one run twice standing in for one never run: executed counts segments, not runs, and missing says which
    log.write_text("".join(json.dumps({"job_id": 2, "curve": "G1", "segment": k}) + "\n" for k in (0, 0, 1)))
    s = summarize(sim, 2)
    assert (s["segments_sent"], s["segments_executed"], s["segments_duplicated"],
            s["segments_missing_in_completed_cycles"]) == (3, 2, 1, 1)
    from edge.cell.simulate_cmd import exactly_once_broken
    assert exactly_once_broken(s) == "1 segments run twice; 1 segments of completed cycles never run"
    assert exactly_once_broken({**s, "segments_duplicated": 0, "segments_missing_in_completed_cycles": 0}) is None


def test_faults_that_never_fired_are_named():
    from edge.cell.simulation import FaultSpec, not_injected
    spec = FaultSpec.parse("estop@G2,kill@fault,mcu-silent@G4,camera-fail@1,camera-fail@5,implausible@2")
    del spec.at_state["estop"]  # what the run injects it takes off the spec
    rows = [{"id": 1}, {"id": 2}]
    seen = {"idle", "capture", "cut_G1", "cut_G2", "fault"}
    assert not_injected(spec, rows, seen) == ["kill@fault", "mcu-silent@G4", "camera-fail@5"]
    assert "NEVER INJECTED: kill@fault" in __import__("edge.cell.simulate_cmd", fromlist=["table"]).table(
        _summary(faults_not_injected=["kill@fault"]), [])


def test_a_run_whose_fault_never_fired_is_no_pass(tmp_path):
    """One cycle cannot reach cycle 3's capture: the run says so and exits 1, not 0."""
    r = edge("--cycles", "1", "--faults", "camera-fail@3", "--out", str(tmp_path / "run"), "--json",
             str(tmp_path / "s.json"))
    assert r.returncode == 1 and "never injected: camera-fail@3" in r.stderr, r.stderr[-2000:]
    import json
    s = json.loads((tmp_path / "s.json").read_text())
    assert s["faults_not_injected"] == ["camera-fail@3"]
