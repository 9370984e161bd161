"""Numbers a command cannot use are refused as usage errors (exit 2, the option named), before any work: not
a traceback (exit 1), a run of hours, or a refusal that reads like a failed calibration or accuracy test."""

from __future__ import annotations

import subprocess
import sys

import pytest


@pytest.mark.parametrize("argv, option", [
    (["accuracy", "--seed", "-1"], "--seed"),  # before: numpy's ValueError, exit 1, read as "over the target"
    (["accuracy", "--positions", "-1"], "--positions"),  # before: exit 3, "calibration refused"
    (["accuracy", "--random-sigma-max-mm", "-5"], "--random-sigma-max-mm"),  # before: accepted, reported
    (["accuracy", "--depth-scale", "nan"], "--depth-scale"),
    (["accuracy", "--depth-offset-mm", "inf"], "--depth-offset-mm"),
    (["calibrate", "--synthetic", "{tmp}/c", "--seed=-1"], "--seed"),
    (["calibrate", "--synthetic", "{tmp}/c", "--count=-3"], "--count"),  # before: "wrote -3 captures", exit 3
    (["calibrate", "--synthetic", "{tmp}/c", "--count", "100000000000"], "--count"),  # before: hung silently
    (["calibrate", "--synthetic", "{tmp}/c", "--depth-scale", "nan"], "--depth-scale"),
    (["synth", "--out", "{tmp}/s", "--count", "100000000000"], "--count"),  # before: MemoryError after a minute
    (["synth", "--out", "{tmp}/s", "--seed", "-1"], "--seed"),
])
def test_a_number_the_command_cannot_use_is_a_usage_error(tmp_path, argv, option):
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    run = subprocess.run([sys.executable, "-m", "edge", *argv], capture_output=True, text=True, timeout=60)
    assert run.returncode == 2, run.stderr[-1500:]
    assert option in run.stderr and "Traceback" not in run.stderr
    assert not any(tmp_path.iterdir())  # refused before anything was written
