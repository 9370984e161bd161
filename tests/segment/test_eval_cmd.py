"""`edge eval-model` end to end on two fresh scenes, and its refusal of training seeds."""

from __future__ import annotations

import json

from edge.cli import main


def test_eval_model_writes_the_summary(tmp_path, capsys):
    out = tmp_path / "eval.json"
    assert main(["eval-model", "--count", "2", "--seed", "910000", "--json", str(out), "--quiet"]) == 0
    doc = json.loads(out.read_text())
    assert doc["scenes"] == 2
    assert set(doc["iou"]) == {"ribs", "spine", "carcass"}
    assert all(0.0 <= v <= 1.0 for v in doc["iou"].values())
    assert 0.0 <= doc["success_rate"] <= 1.0
    assert len(doc["per_scene"]) == 2
    assert "full-pipeline success" in capsys.readouterr().out


def test_training_seeds_are_refused(capsys):
    assert main(["eval-model", "--count", "10", "--seed", "1000005"]) == 2
    assert "overlap" in capsys.readouterr().err
