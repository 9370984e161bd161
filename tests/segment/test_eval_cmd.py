"""`edge eval-model` end to end on two fresh scenes, and its refusal of training seeds."""

from __future__ import annotations

import json

from edge.cli import main
from edge.segment import eval_cmd


def test_eval_model_writes_the_summary(tmp_path, capsys):
    out = tmp_path / "eval.json"
    assert main(["eval-model", "--count", "2", "--seed", "910000", "--json", str(out), "--quiet"]) == 0
    doc = json.loads(out.read_text())
    assert doc["scenes"] == 2
    assert set(doc["iou"]) == {"ribs", "spine", "carcass"}
    assert all(0.0 <= v <= 1.0 for v in doc["iou"].values())
    assert 0.0 <= doc["success_rate"] <= 1.0
    assert len(doc["per_scene"]) == 2
    for key in ("plans_within_tolerance", "keypoints_within_tolerance", "curves_within_tolerance"):
        assert 0.0 <= doc[key] <= 1.0 and 0.0 <= doc["truth_noise"][key] <= 1.0, key
    assert doc["plans_within_tolerance"] == doc["success_rate"]
    assert doc["truth_noise"]["plans"] == doc["planned_from_truth"]
    assert all("truth_noise" in r for r in doc["per_scene"] if r["planned"])
    out = capsys.readouterr().out
    assert "whole plans" in out and "truth + 0.7 px noise" in out
    # every key of the summary is documented in the command's docstring
    missing = [k for k in doc if k != "per_scene" and k not in eval_cmd.__doc__]
    missing += [k for k in doc["truth_noise"] if k not in eval_cmd.__doc__]
    assert not missing, missing


def test_training_seeds_are_refused(capsys):
    assert main(["eval-model", "--count", "10", "--seed", "1000005"]) == 2
    assert "overlap" in capsys.readouterr().err


def test_eval_model_on_labelled_bundles(tmp_path, capsys, sample_bundles):
    out = tmp_path / "eval.json"
    assert main(["eval-model", "--bundles", *map(str, sample_bundles[:2]), "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["scenes"] == 2 and doc["planned_from_truth"] == 2
    assert [r["seed"] for r in doc["per_scene"]] == [p.name for p in sample_bundles[:2]]
    assert doc["iou"]["carcass"] > 0.8  # the shipped model finds the carcass on the other generator's scenes
    assert "curves" in doc["located_rate"]
    assert f"bundle {sample_bundles[0].name}:" in capsys.readouterr().out


def test_eval_model_refuses_a_bundle_without_truth_and_mixed_sources(tmp_path, capsys, sample_bundles):
    import shutil

    bare = tmp_path / "bare"
    shutil.copytree(sample_bundles[0], bare, ignore=shutil.ignore_patterns("truth"))
    assert main(["eval-model", "--bundles", str(bare)]) == 2
    assert "no truth" in capsys.readouterr().err
    assert main(["eval-model", "--bundles", str(bare), "--count", "2"]) == 2
    assert main(["eval-model", "--count", "2"]) == 2


def test_eval_model_scores_labelled_bundles(tmp_path, capsys, sample_bundles):
    """--bundles: the samples scored with and without the depth, through evaluate.score_bundles."""
    docs = {}
    for flag in ([], ["--no-depth"]):
        out = tmp_path / f"b{len(flag)}.json"
        assert main(["eval-model", "--bundles", *map(str, sample_bundles[:2]), "--json", str(out), "--quiet", *flag]) == 0
        docs[bool(flag)] = json.loads(out.read_text())
    for doc in docs.values():
        assert doc["scenes"] == 2 and [r["seed"] for r in doc["per_scene"]] == [p.name for p in sample_bundles[:2]]
        assert all(r["bundle"] for r in doc["per_scene"])
    assert docs[False]["use_depth"] and not docs[True]["use_depth"]
    assert docs[False]["iou"]["carcass"] > docs[True]["iou"]["carcass"]  # the height's outline is the better one
    assert "2 bundles" in capsys.readouterr().out


def test_eval_model_needs_scenes_or_bundles(capsys, sample_bundles):
    assert main(["eval-model", "--seed", "910000"]) == 2
    assert main(["eval-model", "--bundles", str(sample_bundles[0]), "--count", "2", "--seed", "910000"]) == 2
    assert main(["eval-model", "--bundles", str(sample_bundles[0].parent / "no_such_bundle")]) == 2
    err = capsys.readouterr().err
    assert "--count and --seed are required" in err and "either --bundles" in err


def test_bundle_summary_keys_are_documented(tmp_path, sample_bundles):
    out = tmp_path / "b.json"
    assert main(["eval-model", "--bundles", str(sample_bundles[0]), "--json", str(out), "--quiet"]) == 0
    doc = json.loads(out.read_text())
    assert not [k for k in doc if k != "per_scene" and k not in eval_cmd.__doc__]


def test_eval_model_runs_another_strip_network_in_the_spine_pass_and_names_it(tmp_path, capsys, sample_bundles):
    import hashlib
    import shutil

    from edge.segment.infer import _shipped_spine

    shipped, _ = _shipped_spine()
    other = tmp_path / "candidate_strip.onnx"
    shutil.copyfile(shipped, other)
    out = tmp_path / "eval.json"
    assert main(["eval-model", "--bundles", str(sample_bundles[0]), "--spine-model", str(other), "--json", str(out),
                 "--quiet"]) == 0
    doc = json.loads(out.read_text())
    assert doc["spine_pass"] is True  # on even with a model other than the shipped segment model's default
    assert doc["spine_model"] == {"file": str(other), "sha256": hashlib.sha256(other.read_bytes()).hexdigest()}
    assert "candidate_strip.onnx" in capsys.readouterr().out
    # the same file as the shipped one gives the shipped pass's masks, so the same figures
    main(["eval-model", "--bundles", str(sample_bundles[0]), "--spine-pass", "on", "--json", str(tmp_path / "on.json"),
          "--quiet"])
    assert json.loads((tmp_path / "on.json").read_text())["iou"] == doc["iou"]


def test_eval_model_refuses_a_strip_network_with_the_spine_pass_off_or_missing(tmp_path, capsys, sample_bundles):
    assert main(["eval-model", "--bundles", str(sample_bundles[0]), "--spine-model", str(tmp_path / "x.onnx"),
                 "--spine-pass", "off"]) == 2
    assert "--spine-pass off" in capsys.readouterr().err
    assert main(["eval-model", "--bundles", str(sample_bundles[0]), "--spine-model", str(tmp_path / "absent.onnx")]) == 2
    assert "absent.onnx" in capsys.readouterr().err


def test_eval_model_refuses_a_json_path_and_a_size_it_cannot_use_before_evaluating(tmp_path, capsys, sample_bundles):
    assert main(["eval-model", "--bundles", str(sample_bundles[0]), "--json", str(tmp_path), "--quiet"]) == 2
    assert "is a folder" in capsys.readouterr().err
    # not into a bundle it scores: the file would become part of that bundle
    import shutil

    bundle = tmp_path / "b"
    shutil.copytree(sample_bundles[0], bundle)
    for inside in (bundle / "scores.json", bundle / "truth" / "scores.json"):
        assert main(["eval-model", "--bundles", str(bundle), "--json", str(inside), "--quiet"]) == 2
        assert "inside the bundle" in capsys.readouterr().err and not inside.exists()
    for size in ("10x10", "5000x5000", "1281x721"):
        assert main(["eval-model", "--count", "1", "--seed", "910000", "--size", size]) == 2
        assert "not one of the Kinect's colour modes" in capsys.readouterr().err


def test_eval_model_refuses_a_negative_seed_before_loading(capsys):
    assert main(["eval-model", "--quiet", "--count", "1", "--seed", "-5"]) == 2  # before: a traceback, exit 1
    assert "--seed" in capsys.readouterr().err


def test_eval_model_checks_every_bundle_before_segmenting_any(tmp_path, capsys, sample_bundles, monkeypatch):
    import shutil

    from edge.segment import eval_cmd

    bare = tmp_path / "bare"
    shutil.copytree(sample_bundles[0], bare, ignore=shutil.ignore_patterns("truth"))
    segmented = []
    real = eval_cmd._init_worker

    def counting(*a, **kw):
        real(*a, **kw)
        seg = eval_cmd._worker["seg"]
        inner = seg.segment_bundle
        seg.segment_bundle = lambda *b, **k: segmented.append(1) or inner(*b, **k)

    monkeypatch.setattr(eval_cmd, "_init_worker", counting)
    assert main(["eval-model", "--bundles", str(sample_bundles[0]), str(bare), "--quiet"]) == 2
    assert "no truth" in capsys.readouterr().err and segmented == []  # before: the first scored, then refused
    assert main(["eval-model", "--bundles", str(sample_bundles[0]), str(sample_bundles[0]) + "/", "--quiet"]) == 2
    assert "given twice" in capsys.readouterr().err and segmented == []


def test_a_scene_the_gate_refuses_is_no_success_in_the_summary(sample_bundles):
    """The cell cuts nothing from masks its confidence gate refuses: a perfect plan from them is a miss, and
    success_rate stays plans_within_tolerance (before, dropping the gate's verdict changed no test)."""
    from edge.bundle import read_masks
    from edge.segment.evaluate import score_bundles, summarise

    rows = score_bundles([sample_bundles[0]], lambda b: read_masks(sample_bundles[0] / "truth"))
    assert rows[0]["success"]  # the truth's own plan: within tolerance
    row = eval_cmd.gate(dict(rows[0]), {"carcass": 0.99, "ribs": 0.5, "spine": 0.99})
    assert row["unsure"] and row["success"] is False
    s = summarise([row])
    assert s["success_rate"] == s["plans_within_tolerance"] == 0.0
    sure = eval_cmd.gate(dict(rows[0]), {"carcass": 0.99, "ribs": 0.99, "spine": 0.99})
    assert not sure["unsure"] and sure["success"] and summarise([sure])["success_rate"] == 1.0


def test_a_damaged_bundle_among_several_is_named_with_its_folder(tmp_path, capsys, sample_bundles):
    """With twenty bundles given, 'color.png: truncated' alone does not say which (before: it did not)."""
    import shutil

    bad = tmp_path / "site_07"
    shutil.copytree(sample_bundles[1], bad)
    data = (bad / "color.png").read_bytes()
    (bad / "color.png").write_bytes(data[: len(data) // 2])
    assert main(["eval-model", "--bundles", str(sample_bundles[0]), str(bad), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert f"{bad}/color.png" in err, err


def test_training_scenes_must_lie_inside_the_training_seeds():
    from edge.segment.seeds import TRAIN_SEEDS, outside_training

    assert outside_training(TRAIN_SEEDS.start, 1000) is None
    assert outside_training(TRAIN_SEEDS.stop - 5, 5) is None
    for first, count in ((TRAIN_SEEDS.stop - 5, 6), (6_000_000, 1), (TRAIN_SEEDS.start - 1, 2), (TRAIN_SEEDS.start, 0)):
        assert "training seeds" in outside_training(first, count)
