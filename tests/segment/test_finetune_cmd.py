"""`edge finetune` without the train extra: a clear refusal (exit 2), never an import error."""

from __future__ import annotations

import importlib.util

from edge.cli import main
from edge.segment import finetune_cmd


def test_finetune_without_torch_exits_2_naming_the_extra(tmp_path, capsys, monkeypatch):
    real = importlib.util.find_spec
    monkeypatch.setattr(finetune_cmd.importlib.util, "find_spec", lambda name, *a: None if name == "torch" else real(name, *a))
    assert main(["finetune", str(tmp_path / "a"), str(tmp_path / "b"), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "the `train` extra" in err and "torch" in err
    assert not (tmp_path / "out").exists()
