"""The unit file passes `systemd-analyze verify` with no output at all (it exits 0 even on unknown keys)."""

from __future__ import annotations

import configparser
import re
import shutil
import subprocess
import sys

import pytest

from ..conftest import REPO

UNIT = REPO / "systemd" / "edge-cell.service"
INSTALLED_EDGE = "/opt/halfsheep-cell/.venv/bin/edge"


def _verify(path) -> str:
    r = subprocess.run(["systemd-analyze", "verify", str(path)], capture_output=True, text=True, timeout=60)
    return (r.stdout + r.stderr).strip() + ("" if r.returncode == 0 else f"\nexit {r.returncode}")


def _local_copy(tmp_path, extra: str = ""):
    # ExecStart must exist for verify: point it at this checkout's console script (same entry point).
    edge = REPO / ".venv" / "bin" / "edge"
    if not edge.exists():
        found = shutil.which("edge")
        if not found:
            pytest.skip("the `edge` console script is not installed")
        edge = found
    text = UNIT.read_text().replace(INSTALLED_EDGE, str(edge))
    if extra:
        text = text.replace("[Install]", extra + "\n\n[Install]")
    out = tmp_path / "edge-cell.service"
    out.write_text(text)
    return out


needs_systemd = pytest.mark.skipif(shutil.which("systemd-analyze") is None,
                                   reason="systemd-analyze not installed (CI may apt-get install systemd)")


@needs_systemd
def test_unit_verifies_silently(tmp_path):
    assert _verify(_local_copy(tmp_path)) == ""


@needs_systemd
def test_the_check_catches_an_unknown_key(tmp_path):
    bad = _local_copy(tmp_path)
    bad.write_text(bad.read_text().replace("UMask=0077", "UMask=0077\nWatchdogSecs=5"))
    assert "WatchdogSecs" in _verify(bad)


def test_unit_has_what_the_cell_needs():
    cp = configparser.ConfigParser(strict=False, interpolation=None)
    cp.optionxform = str
    cp.read_string(UNIT.read_text())
    s = cp["Service"]
    assert s["Type"] == "notify" and s["Restart"] == "on-failure" and s["RestartPreventExitStatus"] == "78"
    assert s["ProtectSystem"] == "strict" and s["StateDirectory"] == "edge-cell" and "dialout" in s["SupplementaryGroups"]
    assert s["DevicePolicy"] == "closed" and "PrivateDevices" not in s
    assert int(s["WatchdogSec"]) >= 2 and s["User"] == "edge-cell"


SECURITY_TARGET = 2.0


def _exposure(path) -> float:
    r = subprocess.run(["systemd-analyze", "security", "--offline=true", str(path)], capture_output=True,
                       text=True, timeout=60)
    m = re.search(r"Overall exposure level for \S+: ([0-9.]+)", r.stdout + r.stderr)
    assert m, r.stdout + r.stderr
    return float(m.group(1))


@needs_systemd
def test_security_exposure_is_at_most_2(tmp_path):
    assert _exposure(_local_copy(tmp_path)) <= SECURITY_TARGET


@needs_systemd
def test_the_security_check_can_fail(tmp_path):
    weak = _local_copy(tmp_path)
    text = "\n".join(line for line in weak.read_text().splitlines()
                     if not line.startswith(("SystemCallFilter", "ProtectProc", "MemoryDenyWriteExecute")))
    weak.write_text(text)
    assert _exposure(weak) > SECURITY_TARGET


def test_unit_keeps_what_the_cell_opens():
    cp = configparser.ConfigParser(strict=False, interpolation=None)
    cp.optionxform = str
    cp.read_string(UNIT.read_text())
    s = cp["Service"]
    families = s["RestrictAddressFamilies"].split()
    assert "AF_INET" in families and "AF_UNIX" in families  # Modbus TCP; sd_notify and journald
    assert s["UMask"] == "0077" and s["MemoryDenyWriteExecute"] == "yes" and s["RemoveIPC"] == "yes"
    assert s["ProtectProc"] == "invisible" and s["ProcSubset"] == "pid"
    assert "localhost" in s["IPAddressAllow"]  # the simulated cell and a local PLC gateway


MDWE = REPO / "tests" / "cell" / "mdwe.py"


def test_the_mdwe_filter_refuses_writable_executable_memory():
    code = ("import mmap\ntry:\n    mmap.mmap(-1, 4096, prot=mmap.PROT_WRITE | mmap.PROT_EXEC)\n    print('allowed')\n"
            "except PermissionError:\n    print('refused')\n")
    r = subprocess.run([sys.executable, str(MDWE), "-c", code], capture_output=True, text=True, timeout=60)
    assert r.stdout.strip() == "refused", r.stderr


def test_the_whole_daemon_runs_a_cycle_with_the_model_under_memory_deny_write_execute(tmp_path):
    from edge.cell.simulation import FaultSpec, Simulation, summarize
    from edge.config import CellConfig, with_overrides
    cfg = with_overrides(CellConfig(), simulate={"time_scale": 100.0, "mcu_baud": 460800})
    sim = Simulation(cfg, tmp_path / "sim", FaultSpec(), seed=1, segmenter="model",
                     daemon_argv=[sys.executable, str(MDWE), "-m", "edge"])
    obs = sim.run(1)
    assert obs.stuck is None, sim.daemon_log.read_text()[-3000:]
    s = summarize(sim, 1)
    assert s["daemon_crashes"] == 0 and s["segments_executed"] == s["segments_sent"] > 0
    assert s["cycles_completed"] + s["cycles_faulted"] == 1
    assert not [f for f in s["faults"] if f["code"] in ("internal_error", "segment_failed", "model_invalid")]
