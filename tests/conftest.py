"""Shared fixtures (where the spec samples live: the repository's own copies in docs/samples/),
and no silent skips.

Under ``CI=true`` a skipped test fails the run, except the torch-only ones
listed in ``MAY_SKIP_IN_CI`` (torch is the optional ``train`` extra, not
installed in CI): a skip elsewhere means something CI should have had is
missing, and a suite that silently runs less is not a passing suite.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import settings

from edge.bundle import SPEC_SAMPLES_DIR

# CI must not fail by chance: property tests draw the same examples every run
# (derandomize). `make test-explore` (HYPOTHESIS_PROFILE=explore) draws fresh,
# many more, to look for new failures; add any it finds as an @example.
settings.register_profile("ci", derandomize=True)
settings.register_profile("explore", max_examples=400, derandomize=False)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def samples_dir() -> Path:
    return SPEC_SAMPLES_DIR


@pytest.fixture(scope="session")
def sample_bundles(samples_dir: Path) -> list[Path]:
    return sorted(p for p in samples_dir.iterdir() if (p / "color.png").exists())


# The one list of tests allowed to skip under CI=true (path prefixes of node ids).
MAY_SKIP_IN_CI = (
    "tests/segment/test_losses.py",     # training losses: torch
    "tests/segment/test_finetune.py",   # fine-tuning: torch
    "tests/segment/test_strip_training.py",  # the spine pass's training: torch
    "tests/segment/test_export.py",     # the ONNX export: torch and onnx
    "tests/segment/test_soup.py",       # the mean of runs' weights: torch
    "tests/segment/test_randconv.py",   # the random-convolution augmentation: torch
)


def _in_ci() -> bool:
    return os.environ.get("CI", "").lower() == "true"


def _may_skip(nodeid: str) -> bool:
    return nodeid.startswith(MAY_SKIP_IN_CI)


def _fail_skip(report, nodeid: str) -> None:
    if _in_ci() and report.skipped and not _may_skip(nodeid) and not hasattr(report, "wasxfail"):
        reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else str(report.longrepr)
        report.outcome = "failed"
        report.longrepr = f"skipped under CI=true (only {', '.join(MAY_SKIP_IN_CI)} may skip): {reason}"


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    _fail_skip(outcome.get_result(), item.nodeid)


@pytest.hookimpl(hookwrapper=True)
def pytest_make_collect_report(collector):
    outcome = yield
    _fail_skip(outcome.get_result(), collector.nodeid)
