"""The shipped model, loaded once per session (hash-checked)."""

from __future__ import annotations

import pytest

from edge.segment import default_model_path, load_default


@pytest.fixture(scope="session")
def segmenter():
    if not default_model_path().exists():
        pytest.fail(f"shipped model missing at {default_model_path()}")
    return load_default()
