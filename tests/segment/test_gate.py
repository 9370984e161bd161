"""The confidence gate: what it measures, and its thresholds from cell.toml's [segmenter] section."""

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


def test_region_confidence_is_the_winners_mean_probability():
    import numpy as np

    from edge.segment.preprocess import region_confidence

    logits = np.zeros((4, 2, 3), np.float32)
    logits[2, 0, :] = np.log(3.0)  # ribs win the first row with p = 3 / (3 + 1 + 1 + 1) = 0.5
    logits[3, 1, :2] = np.log(7.0)  # spine wins two pixels with p = 0.7
    conf = region_confidence(logits)
    assert conf["ribs"] == pytest.approx(0.5) and conf["spine"] == pytest.approx(0.7)
    assert conf["carcass"] == 0.0  # wins nowhere (the last pixel is a four-way tie: background)
