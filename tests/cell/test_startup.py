"""Start-up: install-class errors exit 78 with nothing written; STOP on every MCU open; mcu_running.

Real processes: `edge run` as systemd runs it, the simulated MCU on a pty.
"""

from __future__ import annotations

import subprocess
import sys
import time

from edge.cell.mcu import Mcu
from edge.cell.startup import EXIT_INSTALL, startup_fault
from edge.config import CellConfig, render_example, with_overrides
from firmware_protocol.job import job_from_curves
from firmware_protocol.link import McuLink
from firmware_protocol.sim import SimProcess, read_exec_log

from .helpers import free_port


def edge_run(tmp_path, edit=lambda text: text, **sections):
    cfg = with_overrides(CellConfig(), cell={"state_dir": str(tmp_path / "state"), "startup_timeout_s": 0.5,
                                             **sections.pop("cell", {})},
                         modbus={"host": "127.0.0.1", "port": free_port()}, **sections)
    cfg = with_overrides(cfg, modbus={"status": with_overrides(cfg, modbus={}).modbus.status.__class__(
        enabled=True, host="127.0.0.1", port=free_port())})
    path = tmp_path / "cell.toml"
    path.write_text(edit(render_example(cfg)))
    return subprocess.run([sys.executable, "-m", "edge", "run", "--config", str(path)], capture_output=True,
                          text=True, timeout=120)


def test_a_model_that_is_not_the_expected_one_exits_78_before_writing_anything(tmp_path):
    import hashlib

    from edge.segment.infer import default_model_path
    model = default_model_path()
    good = hashlib.sha256(model.read_bytes()).hexdigest()
    r = edge_run(tmp_path, edit=lambda t: t.replace(good, "0" * 64),  # a file that is not the one named
                 segmenter={"source": "model", "model_path": str(model), "expected_sha256": good})
    assert r.returncode == EXIT_INSTALL, r.stderr[-2000:]
    assert "segmenter.expected_sha256" in r.stdout + r.stderr and "changed or truncated" in r.stdout + r.stderr
    assert not (tmp_path / "state").exists()  # no journal, no bundle folder


def test_a_state_dir_that_cannot_be_written_exits_78(tmp_path):
    (tmp_path / "blocker").write_text("a file where the state folder's parent should be")
    r = edge_run(tmp_path, cell={"state_dir": str(tmp_path / "blocker" / "state")}, segmenter={"source": "truth"})
    assert r.returncode == EXIT_INSTALL and "state_dir_unwritable" in r.stdout + r.stderr


def test_camera_options_the_camera_does_not_take_exit_78(tmp_path):
    r = edge_run(tmp_path, segmenter={"source": "truth"}, camera={"kind": "sim", "options": {"sources": ["/nowhere"],
                                                                                           "lens": "fisheye"}})
    assert r.returncode == EXIT_INSTALL and "camera_config_invalid" in r.stdout + r.stderr
    assert not (tmp_path / "state").exists()


def test_io_that_does_not_answer_exits_1_to_be_retried(tmp_path, sample_bundles):
    r = edge_run(tmp_path, segmenter={"source": "truth"},
                 camera={"kind": "sim", "options": {"sources": [str(sample_bundles[0])]}})
    assert r.returncode == 1 and "modbus_lost" in r.stdout + r.stderr


def test_an_mcu_found_running_gets_stop_on_open_and_is_a_fault(tmp_path):
    log = tmp_path / "exec.jsonl"
    curves = {f"G{k}": [(400 + 150 * k + 5 * i, 300 + 3 * i, 30) for i in range(60)] for k in range(1, 6)}
    with SimProcess(["--time-scale", "1", "--watchdog-ms", "3000"], exec_log=log) as sim:
        other = McuLink(sim.path)  # another host (a tool, an old daemon) starts a job, then goes away
        other.open()
        other.clear_fault()
        other.start_job(job_from_curves(41, curves))
        end = time.monotonic() + 10
        while other.poll(0.02).state != "running" or not read_exec_log(log):
            assert time.monotonic() < end
        other.close()  # no STOP: the MCU runs on until its watchdog (3 s here)
        mcu = Mcu(with_overrides(CellConfig(), mcu={"port": sim.path}).mcu)
        mcu.open()
        opened_t = time.time()
        try:
            st = mcu.status_at_open
            # STOP goes out before HELLO: stopped (or still braking) mid-job, never idle
            assert st.state in ("running", "stopped") and st.job_id == 41
            assert startup_fault([], st, cut_jobs=set(), low_disk=None)[1] == "mcu_running"
            end = time.monotonic() + 2
            while mcu.status().state == "running":
                mcu.poll(0.0)
                assert time.monotonic() < end, "the MCU did not stop after the open's STOP"
                time.sleep(0.01)
        finally:
            mcu.close()
    late = [r for r in read_exec_log(log) if r["wall_s"] > opened_t + 0.5]  # braking takes what it takes
    assert late == [], f"{len(late)} segments executed after the open's STOP"
