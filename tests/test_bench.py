"""The quick benchmarks run and print their tables (a planner change had broken bench/conditioning.py
unseen: `make bench` is no test). The slow ones (segment, capture, link, cycle) are left to `make bench`."""

from __future__ import annotations

import subprocess
import sys

import pytest

from .conftest import REPO


@pytest.mark.parametrize("script, args, table, baseline", [
    ("conditioning.py", ["--count", "1", "--quiet"], "plans within 10 mm | edge.planner", "| v1 (frozen)"),
    ("plan.py", ["--runs", "3"], "plan+lift", "| full frame |"),
])
def test_a_quick_benchmark_runs_and_prints_its_table_beside_its_baseline(script, args, table, baseline):
    r = subprocess.run([sys.executable, str(REPO / "bench" / script), *args], capture_output=True, text=True,
                       timeout=300, cwd=REPO)
    assert r.returncode == 0, r.stderr[-2000:]
    header = next(line for line in r.stdout.splitlines() if table in line)
    assert baseline in header  # the baseline measured beside it, in the same table (before: only the header's start)
    # (whether the baseline is really another computation is a timing, 1.1x to 2x on a loaded machine: no test)

