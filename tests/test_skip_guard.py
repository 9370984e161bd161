"""Under CI=true a skip outside the torch-only list fails the run (the conftest hook)."""

from __future__ import annotations

import os
import subprocess
import sys

from .conftest import MAY_SKIP_IN_CI, REPO


def _pytest(tmp_path, body: str, ci: str):
    test = tmp_path / "tests" / "test_demo.py"
    test.parent.mkdir()
    (tmp_path / "tests" / "__init__.py").write_text("")
    (tmp_path / "tests" / "conftest.py").write_text((REPO / "tests" / "conftest.py").read_text())
    test.write_text(body)
    env = {**os.environ, "CI": ci}
    return subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "tests"], cwd=tmp_path,
                          capture_output=True, text=True, env=env, timeout=120)


def test_a_skip_fails_under_ci(tmp_path):
    body = "import pytest\n\ndef test_x():\n    pytest.skip('no hardware')\n"
    r = _pytest(tmp_path, body, "true")
    assert r.returncode == 1 and "skipped under CI=true" in r.stdout
    (tmp_path / "local").mkdir()
    assert _pytest(tmp_path / "local", body, "").returncode == 0  # outside CI a skip is a skip


def test_a_module_level_skip_fails_under_ci(tmp_path):
    r = _pytest(tmp_path, "import pytest\npytest.importorskip('no_such_module_here')\n", "true")
    assert r.returncode != 0 and "skipped under CI=true" in r.stdout


def test_the_torch_only_tests_are_the_listed_ones():
    for path in MAY_SKIP_IN_CI:
        assert "torch" in (REPO / path).read_text()
