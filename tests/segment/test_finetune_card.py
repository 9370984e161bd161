"""The fine-tune's model card (training.finetune_card), rendered from a run's record: no torch needed."""

from __future__ import annotations

import json

import pytest

from tests.conftest import REPO
from training.finetune_card import card


@pytest.mark.parametrize("with_strip", [True, False], ids=["first with a strip stage", "before the strip stage"])
def test_the_card_of_an_older_record_still_renders(with_strip):
    """Records from before the strip share and the strip batch were recorded (or before the strip stage)
    are rescored too: their card says the segment network's own minutes and the strip batch of then."""
    facts = json.loads((REPO / "models" / "site_example" / "finetune.json").read_text())
    facts.pop("strip_share", None)
    facts.pop("spine_ends", None)  # from before edge finetune chose how far to carry the spine's ends on
    facts["spine_model"] = {"file": "spine_strip.onnx", "sha256": "ab" * 32, "base": "models/spine_strip.pt",
                            "strips": 40, "steps": 300, "train_s": 222.0, "budget_s": 222.0, "lr": 1e-3,
                            "end_share": 0.5, "iou_training_strips": [0.8, 0.9]} if with_strip else None
    text = card(facts, {"held_out": "held out"}, {"held_out": "| table |"})
    segment_min = facts["minutes_budget"] - (3.7 if with_strip else 0)
    assert f"in {segment_min:.1f} min of the {facts['minutes_budget']:g} min budget" in text
    assert ("300 steps of 8 in 3.7 min (3.7 min budget)" in text) == with_strip
    assert "| spine ends | not carried on" in text
    facts["spine_ends"] = {"mm": 0.0, "chosen": "given"}  # --spine-end-mm 0: nothing recorded, nothing moves
    assert "| spine ends | 0 mm, given with `--spine-end-mm`: not carried on" in card(facts, {}, {})


def test_the_shipped_site_examples_card_is_its_record_rendered():
    """models/site_example's card says what its finetune.json holds, to the byte: neither was edited alone."""
    from training.finetune_card import card_of_record

    folder = REPO / "models" / "site_example"
    assert card_of_record(json.loads((folder / "finetune.json").read_text())) == (folder / "card.md").read_text()
