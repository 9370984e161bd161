"""Shared fixtures: where the spec samples live (the repository's own copies in docs/samples/)."""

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
