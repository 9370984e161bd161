"""Shared fixtures: where the spec samples live (../shared beside the checkout)."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
SAMPLES = SHARED / "samples"


@pytest.fixture(scope="session")
def samples_dir() -> Path:
    if not SAMPLES.is_dir():
        pytest.skip(f"spec samples not found at {SAMPLES}")
    return SAMPLES


@pytest.fixture(scope="session")
def sample_bundles(samples_dir: Path) -> list[Path]:
    return sorted(p for p in samples_dir.iterdir() if (p / "color.png").exists())
