"""onnxruntime writes nothing under $HOME when edge loads a model (its telemetry is off)."""

from __future__ import annotations

import os
import subprocess
import sys


def test_loading_the_model_writes_nothing_under_home(tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("ORT_DISABLE_TELEMETRY", "XDG_CACHE_HOME")}
    env["HOME"] = str(tmp_path)
    code = "from edge.segment import load_default; load_default()"
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    assert list(tmp_path.iterdir()) == [], list(tmp_path.rglob("*"))
