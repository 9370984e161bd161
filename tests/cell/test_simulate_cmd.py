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
