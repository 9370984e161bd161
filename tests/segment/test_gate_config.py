"""The confidence gate's thresholds come from cell.toml's [segmenter] section."""

from __future__ import annotations

import pytest

from edge.cell.devices import MaskSource
from edge.config import ConfigError, SegmenterSection, config_from_dict


def test_the_config_sets_the_gate():
    src = MaskSource(SegmenterSection(min_rib_confidence=0.5, min_spine_confidence=0.25))
    assert src._segmenter.min_confidence == {"ribs": 0.5, "spine": 0.25}


def test_a_bad_threshold_is_refused_with_its_key():
    with pytest.raises(ConfigError) as err:
        config_from_dict({"segmenter": {"min_spine_confidence": 1.5}})
    assert "min_spine_confidence" in str(err.value)
