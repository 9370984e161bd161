"""The unit file passes `systemd-analyze verify` with no output at all (it exits 0 even on unknown keys)."""

from __future__ import annotations

import configparser
import shutil
import subprocess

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
    bad.write_text(bad.read_text().replace("UMask=0027", "UMask=0027\nWatchdogSecs=5"))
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
