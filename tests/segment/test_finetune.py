"""The fine-tuning path end to end, tiny: labelled capture -> truth masks -> a few steps from the shipped weights."""

from __future__ import annotations

import json
import shutil

import cv2
import pytest

torch = pytest.importorskip("torch", reason="the train extra (torch) is not installed")

from training import labels, train  # noqa: E402


def test_finetune_from_shipped_weights_on_a_labelled_capture(tmp_path, sample_bundles, monkeypatch):
    from edge.bundle import read_bundle

    src = sample_bundles[1]
    cap = tmp_path / "captures" / "capture_0001"
    shutil.copytree(src, cap, ignore=shutil.ignore_patterns("truth"))
    truth = read_bundle(src).truth
    polys = {}
    for name, key in (("carcass", "body"), ("ribs", "ribs"), ("spine", "spine")):
        cs, _ = cv2.findContours(truth[key].astype("uint8"), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        polys[name] = [(c[:, 0, :] + 1.0).tolist() for c in cs if len(c) >= 3]
    doc = {"DataSource": ["capture_0001/color.png"], "LabelData": [polys]}
    (tmp_path / "captures" / "labels.json").write_text(json.dumps(doc))
    assert labels.main([str(tmp_path / "captures" / "labels.json")]) == 0

    out = tmp_path / "ft"
    rc = train.main(["--out", str(out), "--cache-root", str(tmp_path / "cache"), "--no-synth", "--bundles", str(cap),
                     "--init", str(train.REPO / "models" / "segment_sepunet.pt"), "--steps", "2", "--batch", "2",
                     "--warmup", "1", "--lr", "1e-4", "--workers", "0", "--low-res-frac", "0", "--bn-batches", "2",
                     "--val-every", "1000"])
    assert rc == 0
    final = torch.load(out / "final.pt", map_location="cpu", weights_only=False)
    assert final["step"] == 2 and final["network"] == "sepunet"
    metrics = json.loads((out / "val_metrics.json").read_text())
    # Starting from the shipped weights, two tiny steps keep the carcass found.
    assert metrics["carcass"] > 0.8


def test_the_weights_average_keeps_a_value_that_does_not_move_exact():
    # a frozen weight or BatchNorm statistic must come out of the EMA bit for bit, whichever pick wins
    net = torch.nn.Sequential(torch.nn.Conv2d(3, 4, 3), torch.nn.BatchNorm2d(4))
    with torch.no_grad():
        net[1].running_var.uniform_(0.1, 3.0)
    ema = train.EMA(net, 0.995)
    before = {k: v.clone() for k, v in net.state_dict().items()}
    with torch.no_grad():
        net[0].bias.add_(1.0)
    for _ in range(50):
        ema.update(net)
    assert torch.equal(ema.state["1.running_var"], before["1.running_var"])
    assert torch.equal(ema.state["0.weight"], before["0.weight"])
    assert not torch.equal(ema.state["0.bias"], before["0.bias"])  # what moved is averaged


@pytest.mark.parametrize("freeze", ["bn", "low"])
def test_frozen_parts_keep_the_base_and_the_rest_learns(tmp_path, sample_bundles, freeze):
    base = train.REPO / "models" / "segment_sepunet.pt"
    out = tmp_path / "ft"
    rc = train.main(["--out", str(out), "--cache-root", str(tmp_path / "cache"), "--no-synth",
                     "--bundles", str(sample_bundles[1]), "--init", str(base), "--steps", "3", "--batch", "2",
                     "--warmup", "1", "--lr", "1e-3", "--workers", "0", "--low-res-frac", "0", "--val-every", "1000",
                     "--freeze", freeze])
    assert rc == 0
    before = torch.load(base, map_location="cpu", weights_only=False)["model"]
    final = torch.load(out / "final.pt", map_location="cpu", weights_only=False)
    assert final["chosen"] in ("live", "ema")  # no BatchNorm re-estimation when the statistics are frozen
    after = final["model"]
    stats = [k for k in before if k.endswith(("running_mean", "running_var"))]
    assert stats and all(torch.equal(before[k], after[k]) for k in stats)
    frozen = train.FREEZE[freeze]
    for k in before:
        if k in stats or not before[k].is_floating_point():
            continue
        same = torch.equal(before[k], after[k])
        assert same == k.startswith(frozen), k  # frozen stages unchanged, everything else moved


def test_edge_finetune_offers_the_freezes_training_knows():
    from edge.segment.finetune_cmd import FREEZE_NAMES

    assert FREEZE_NAMES == tuple(train.FREEZE)


def test_a_freeze_the_network_has_no_stages_for_is_refused(tmp_path, sample_bundles):
    rc = train.main(["--out", str(tmp_path / "ft"), "--cache-root", str(tmp_path / "cache"), "--no-synth",
                     "--bundles", str(sample_bundles[1]), "--network", "deeplabv3plus_r18", "--steps", "1",
                     "--workers", "0", "--freeze", "low"])
    assert rc == 2
    assert "has no enc2" in (tmp_path / "ft" / "train.log").read_text()


def test_split_holds_out_a_spread_quarter_whatever_the_order():
    from pathlib import Path

    from training.finetune import split

    names = [Path("site") / f"site_{i:02d}" for i in range(1, 21)]
    rest, held = split(list(reversed(names)))
    assert [p.name for p in held] == ["site_03", "site_07", "site_11", "site_15", "site_19"]
    assert sorted(rest + held) == names and len(rest) == 15
    assert split(names[:2]) == ([names[0]], [names[1]])  # at least one held out
    with pytest.raises(ValueError, match="at least 2"):
        split(names[:1])


@pytest.fixture(scope="module")
def tiny_plant(tmp_path_factory):
    """Three labelled bundles of the project's generator (seeds outside its training ranges)."""
    from edge.bundle import write_bundle
    from edge.synth import generate_scene

    root = tmp_path_factory.mktemp("plant")
    return [write_bundle(generate_scene(930_000 + i), root / f"cap_{i:02d}") for i in range(3)]


def test_edge_finetune_end_to_end_on_a_tiny_budget(tmp_path, tiny_plant, capsys):
    from edge.cli import main
    from edge.config import config_from_dict
    from edge.segment import Segmenter
    from edge.segment.model_file import read_sidecar, sha256_of_file
    from edge.segment.shipped import SPINE_SHA256

    out = tmp_path / "site"
    rc = main(["finetune", *map(str, tiny_plant), "--out", str(out), "--minutes", "0.02", "--batch", "2",
               "--bn-batches", "1", "--note", "three synthetic captures"])
    assert rc == 0
    printed = capsys.readouterr().out
    assert "holding out 1: cap_01" in printed and "| before (base) | after (fine-tuned) |" in printed
    digest = sha256_of_file(out / "model.onnx")
    assert read_sidecar(out / "model.onnx") == digest
    facts = json.loads((out / "finetune.json").read_text())
    assert facts["held_out"] == [str(tiny_plant[1])] and facts["steps"] >= 1
    assert facts["model"]["sha256"] == digest
    assert facts["freeze"] == "bn" and facts["final_pick"] in ("live", "ema")  # the default keeps the statistics
    assert facts["loss"] == "ce_dice"
    assert facts["after"]["held_out"]["summary"]["scenes"] == 1
    card = (out / "card.md").read_text()
    assert digest in card and facts["base"]["sha256"] in card and "three synthetic captures" in card
    assert "`" + str(tiny_plant[1]) + "`" in card.split("held out by")[1].splitlines()[0]
    # the strip network adapted beside it, scored with the model, recorded and hash-checked like it
    strip = facts["spine_model"]
    assert strip["file"] == "spine_strip.onnx" and strip["steps"] >= 1 and strip["strips"] > 0
    assert read_sidecar(out / "spine_strip.onnx") == strip["sha256"] == sha256_of_file(out / "spine_strip.onnx")
    assert strip["sha256"] != SPINE_SHA256 and strip["sha256"] in card
    assert facts["after"]["held_out"]["summary"]["spine_pass"]
    assert facts["before"]["held_out"]["summary"]["spine_pass"]  # the shipped base: the shipped strip network
    # how far the spine's ends are carried on: chosen on the training bundles, in the model file, on the card
    from edge.segment.spine_ends import METADATA_KEY
    from training.spine_end_choice import GRID_MM, best_of

    ends = facts["spine_ends"]
    assert [r["mm"] for r in ends["grid"]] == list(GRID_MM) and ends["bundles"] == 2 and ends["chosen"] == "training bundles"
    assert ends["mm"] == best_of(ends["grid"])["mm"]
    assert Segmenter(out / "model.onnx", spine_pass=False).spine_end_mm == ends["mm"]
    assert facts["after"]["held_out"]["summary"]["spine_end_mm"] == ends["mm"]
    assert "| spine ends | " in card and "chosen on the 2 training bundles" in card
    # the cell takes both through [segmenter] model_path and spine_model_path, checked against the sidecars
    cfg = config_from_dict({"segmenter": {"model_path": str(out / "model.onnx"),
                                          "spine_model_path": str(out / "spine_strip.onnx")}})
    from edge.cell.devices import MaskSource

    assert MaskSource(cfg.segmenter).model["spine_model"]["sha256"] == strip["sha256"]
    seg = Segmenter(cfg.segmenter.model_path, expected_sha256=digest, min_confidence={},
                    spine_pass=(cfg.segmenter.spine_model_path, strip["sha256"]))
    from edge.bundle import read_bundle

    assert seg.segment(read_bundle(tiny_plant[1]).color_bgr)["body"].any()
    # scoring again (after a planner change) gives the same figures for the same planner
    from training.finetune import rescore

    (out / "card.md").unlink()
    assert rescore(out) == 0
    again = json.loads((out / "finetune.json").read_text())
    for when in ("before", "after"):
        assert again[when]["held_out"]["summary"] == facts[when]["held_out"]["summary"]
    assert (out / "card.md").read_text() == card
    # the shipped weights moved on: the base from git is scored as the shipped model was, the spine pass on
    older = tmp_path / "older.pt"
    shutil.copyfile(train.REPO / "models" / "segment_sepunet.pt", older)
    assert rescore(out, base_file=older) == 0
    moved = json.loads((out / "finetune.json").read_text())
    assert "older.pt" in moved["base"]["before_model"] and "spine pass on" in moved["base"]["before_model"]
    assert moved["before"]["held_out"]["summary"]["spine_pass"] == facts["before"]["held_out"]["summary"]["spine_pass"]
    assert rescore(out, base_file=older) == 0  # and again: still scored as the shipped model was
    again = json.loads((out / "finetune.json").read_text())
    assert "spine pass on" in again["base"]["before_model"]
    # a strip network that is not the recorded one is not scored as the run's
    (out / "spine_strip.onnx").write_bytes((out / "spine_strip.onnx").read_bytes() + b"\0")
    assert rescore(out, base_file=older) == 2


def test_edge_finetune_refuses_bad_input_before_training(tmp_path, tiny_plant, capsys):
    from edge.cli import main

    out = tmp_path / "x"
    assert main(["finetune", str(tiny_plant[0]), "--out", str(out)]) == 2
    assert "at least 2" in capsys.readouterr().err
    bare = tmp_path / "bare"
    shutil.copytree(tiny_plant[0], bare, ignore=shutil.ignore_patterns("truth"))
    assert main(["finetune", str(bare), str(tiny_plant[1]), "--out", str(out)]) == 2
    assert "no truth" in capsys.readouterr().err
    assert main(["finetune", *map(str, tiny_plant[:2]), "--test", str(tiny_plant[0]), "--out", str(out)]) == 2
    assert not out.exists()
    # --out is checked before the minutes are spent: a file, or a folder holding an earlier run's model
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    assert main(["finetune", *map(str, tiny_plant[:2]), "--out", str(a_file)]) == 2
    assert "is a file" in capsys.readouterr().err and a_file.read_text() == "x"
    earlier = tmp_path / "earlier"
    earlier.mkdir()
    (earlier / "model.onnx").write_bytes(b"an earlier run")
    assert main(["finetune", *map(str, tiny_plant[:2]), "--out", str(earlier)]) == 2
    assert "already holds model.onnx" in capsys.readouterr().err
    assert (earlier / "model.onnx").read_bytes() == b"an earlier run"
    # nor inside a bundle given (training or test): its files would become part of that bundle
    for flag, inside in (("--out", tiny_plant[1] / "site"), ("--work", tiny_plant[0] / "truth" / "w")):
        outs = ["--out", str(out)] if flag == "--work" else []
        assert main(["finetune", *map(str, tiny_plant[:2]), flag, str(inside), *outs]) == 2
        assert "inside the bundle" in capsys.readouterr().err and not inside.exists()


def test_edge_finetune_without_the_strip_stage_writes_no_strip_network(tmp_path, tiny_plant):
    from edge.cli import main

    out = tmp_path / "site"
    assert main(["finetune", *map(str, tiny_plant), "--out", str(out), "--minutes", "0.01", "--batch", "2",
                 "--bn-batches", "1", "--strip-share", "0", "--spine-end-mm", "3"]) == 0
    facts = json.loads((out / "finetune.json").read_text())
    assert facts["spine_model"] is None and not (out / "spine_strip.onnx").exists()
    assert not facts["after"]["held_out"]["summary"]["spine_pass"]  # auto: no strip network for this model
    card = (out / "card.md").read_text()
    assert "none adapted" in card
    # a length given is written as given, and the cell's segmenter takes it from the file
    from edge.segment import Segmenter

    assert facts["spine_ends"] == {"mm": 3.0, "chosen": "given"} and "3 mm, given with `--spine-end-mm`" in card
    assert Segmenter(out / "model.onnx", spine_pass=False).spine_end_mm == 3.0


@pytest.mark.parametrize("args, words", [
    (["--minutes", "nan"], "--minutes"),          # before: a training with no end
    (["--minutes", "inf"], "--minutes"),
    (["--threads", "0"], "--threads"),            # before: a ValueError traceback, exit 1
    (["--batch", "0"], "--batch"),
    (["--bn-batches", "0"], "--bn-batches"),
    (["--ema", "1.0"], "--ema"),
    (["--warmup", "-1"], "--warmup"),
    (["--lr", "nan"], "--lr"),
    (["--strip-share", "1"], "--strip-share"),  # nothing left for the segment network
    (["--strip-share", "-0.1"], "--strip-share"),
    (["--minutes", "1e-300"], "give more minutes"),  # before: a card claiming 10**299 samples/s
    (["--minutes", "5e-324", "--strip-share", "0.9"], "give more minutes"),  # before: a 0 s budget, read as none
    (["--spine-end-mm", "40"], "--spine-end-mm"),
    (["--spine-end-mm", "nan"], "--spine-end-mm"),
])
def test_edge_finetune_refuses_numbers_it_cannot_run_before_training(tmp_path, tiny_plant, capsys, args, words):
    from edge.cli import main

    assert main(["finetune", *map(str, tiny_plant[:2]), "--out", str(tmp_path / "x"), *args]) == 2
    assert words in capsys.readouterr().err and not (tmp_path / "x").exists()


@pytest.mark.parametrize("work", ["a file", "below a file", "an earlier run", "the shipped models"])
def test_edge_finetune_refuses_a_work_folder_it_would_harm_or_cannot_use(tmp_path, tiny_plant, capsys, work):
    """The scratch folder's checkpoints, cache and exports must not land on an earlier run's results or on
    the shipped models (an export there was recorded as the shipped model)."""
    from edge.cli import main

    (tmp_path / "w").write_text("x")
    earlier = tmp_path / "earlier"
    earlier.mkdir()
    (earlier / "model.onnx").write_bytes(b"an earlier run's model")
    folder = {"a file": tmp_path / "w", "below a file": tmp_path / "w" / "sub", "an earlier run": earlier,
              "the shipped models": train.REPO / "models"}[work]
    before = {p: p.stat().st_mtime_ns for p in (train.REPO / "models").iterdir()}
    assert main(["finetune", *map(str, tiny_plant[:2]), "--out", str(tmp_path / "x"), "--work", str(folder)]) == 2
    err = capsys.readouterr().err
    assert "--work" in err and "Traceback" not in err, err
    assert (earlier / "model.onnx").read_bytes() == b"an earlier run's model"
    assert {p: p.stat().st_mtime_ns for p in (train.REPO / "models").iterdir()} == before


def _a_run(tmp_path, base_sha256: str | None = None, **changes):
    """A fine-tune's output folder as the command leaves it (site_example's record, a stand-in model with its
    sidecar, no strip network), from the shipped base weights unless ``base_sha256`` names others; other
    fields of the record as given."""
    import hashlib

    from edge.segment.model_file import sha256_of_file

    out = tmp_path / "run"
    out.mkdir(exist_ok=True)
    (out / "model.onnx").write_bytes(b"a model")
    digest = hashlib.sha256(b"a model").hexdigest()
    (out / "model.onnx.sha256").write_text(f"{digest}  model.onnx\n")
    facts = json.loads((train.REPO / "models" / "site_example" / "finetune.json").read_text())
    facts.update(model={"file": "model.onnx", "sha256": digest}, spine_model=None, test=[])
    facts["base"]["sha256"] = base_sha256 or sha256_of_file(train.REPO / "models" / "segment_sepunet.pt")
    facts.update(changes)
    (out / "finetune.json").write_text(json.dumps(facts))
    return out


def test_rescore_refuses_a_base_that_is_not_the_recorded_one(tmp_path, capsys):
    """The shipped weights move on; a 'before' column scored with them under the old base's name is wrong."""
    from training.finetune import rescore

    out = _a_run(tmp_path, base_sha256="0" * 64)
    assert rescore(out) == 2  # before: scored the current shipped model as that base
    assert "is not the base finetune.json records" in capsys.readouterr().err


@pytest.mark.parametrize("record", ['{"model": {"file": "model.onnx"', '{"base": {}}', "[1, 2]", None])
def test_rescore_of_a_record_it_cannot_read_says_so(tmp_path, capsys, record):
    from training.finetune import rescore

    out = tmp_path / "run"
    out.mkdir()
    (out / "model.onnx").write_bytes(b"a model")
    if record is None:  # a well-formed record whose held-out bundle is gone
        _a_run(tmp_path, held_out=[str(tmp_path / "gone")])
    else:
        (out / "finetune.json").write_text(record)
    assert rescore(out) == 2  # before: JSONDecodeError, KeyError, TypeError or BundleError tracebacks
    assert "finetune.json" in capsys.readouterr().err


def test_edge_finetune_refuses_a_base_that_is_not_a_segment_network_before_any_work(tmp_path, tiny_plant, capsys):
    from edge.cli import main

    shipped = train.REPO / "models" / "segment_sepunet.pt"
    truncated = tmp_path / "cut.pt"
    truncated.write_bytes(shipped.read_bytes()[:1000])
    import torch

    from training import nets
    other = tmp_path / "deeplab.pt"  # a network make train-compare trains, which the cell does not run
    torch.save({"network": "deeplabv3plus_r18", "model": nets.build("deeplabv3plus_r18").state_dict()}, other)
    misfit = tmp_path / "older.pt"  # names the cell's network, holds weights of another shape
    torch.save({"network": "sepunet", "model": {"stem.0.0.weight": torch.zeros(1)}}, misfit)
    for base, words in ((truncated, "not a checkpoint torch can read"),
                        (train.REPO / "models" / "segment_sepunet.onnx", "not a checkpoint torch can read"),
                        (train.REPO / "models" / "spine_strip.pt", "the spine pass's strip network"),
                        (other, "a deeplabv3plus_r18 network"),
                        (misfit, "do not fit")):  # before: a traceback after the export
        rc = main(["finetune", *map(str, tiny_plant[:2]), "--out", str(tmp_path / "x"), "--base", str(base)])
        err = capsys.readouterr().err
        assert rc == 2 and words in err and "Traceback" not in err, err
        assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("work", ["x", "x/scratch", "."])
def test_edge_finetune_refuses_a_work_folder_overlapping_the_results(tmp_path, tiny_plant, capsys, work):
    from edge.cli import main

    out = tmp_path / "x"
    assert main(["finetune", *map(str, tiny_plant[:2]), "--out", str(out), "--work", str(tmp_path / work)]) == 2
    assert "overlap" in capsys.readouterr().err and not out.exists()


@pytest.mark.parametrize("seed", ["-1", str(2 ** 64)])
def test_edge_finetune_refuses_a_seed_numpy_or_torch_cannot_take(tmp_path, tiny_plant, capsys, seed):
    from edge.cli import main

    assert main(["finetune", *map(str, tiny_plant[:2]), "--out", str(tmp_path / "x"), "--seed", seed]) == 2
    assert "--seed" in capsys.readouterr().err and not (tmp_path / "x").exists()  # before: a traceback, exit 1


def test_edge_finetune_refuses_a_budget_beyond_a_day(tmp_path, tiny_plant, capsys):
    from edge.cli import main

    for minutes in ("1e308", "1441"):  # before: an endless budget, the schedule never decaying
        assert main(["finetune", *map(str, tiny_plant[:2]), "--out", str(tmp_path / "x"), "--minutes", minutes]) == 2
        assert "up to 1440" in capsys.readouterr().err


def test_an_interrupted_finetune_leaves_no_model_the_cell_would_take(tmp_path, tiny_plant, monkeypatch):
    from edge.config import ConfigError, config_from_dict
    from edge.cli import main
    from training import finetune

    def interrupted(*args, **kw):
        raise KeyboardInterrupt

    monkeypatch.setattr(finetune, "_write_results", interrupted)
    out = tmp_path / "site"
    with pytest.raises(KeyboardInterrupt):
        main(["finetune", *map(str, tiny_plant[:2]), "--out", str(out), "--minutes", "0.01", "--batch", "2",
              "--bn-batches", "1"])
    assert (out / "model.onnx").exists() and not (out / "model.onnx.sha256").exists()
    with pytest.raises(ConfigError):  # no hash beside it: refused at start, as any model without one
        config_from_dict({"segmenter": {"model_path": str(out / "model.onnx")}})


def test_the_cache_of_a_bundle_relabelled_in_place_is_rendered_again(tmp_path, tiny_plant):
    import numpy as np

    from training import data

    bundle = tmp_path / "cap"
    shutil.copytree(tiny_plant[0], bundle)
    first = data.build_cache(tmp_path / "cache", [("bundles", bundle)], workers=1, log=lambda *a: None)
    assert (np.asarray(first.arrays["crop_lab"][0]) == 2).any()
    ribs = cv2.imread(str(bundle / "truth" / "ribs.png"), cv2.IMREAD_UNCHANGED)
    cv2.imwrite(str(bundle / "truth" / "ribs.png"), ribs * 0)
    said = []
    again = data.build_cache(tmp_path / "cache", [("bundles", bundle)], workers=1, log=said.append)
    assert not any("reusing" in s for s in said)
    assert not (np.asarray(again.arrays["crop_lab"][0]) == 2).any()


def test_a_budget_run_ends_its_schedule_at_the_step_cap_too(tmp_path, sample_bundles):
    # a fast machine reaches --steps before the clock: the learning rate must have decayed by then
    out = tmp_path / "ft"
    rc = train.main(["--out", str(out), "--cache-root", str(tmp_path / "cache"), "--no-synth",
                     "--bundles", str(sample_bundles[1]), "--init", str(train.REPO / "models" / "segment_sepunet.pt"),
                     "--steps", "4", "--batch", "1", "--warmup", "0", "--lr", "1e-4", "--workers", "0",
                     "--low-res-frac", "0", "--val-every", "1000", "--bn-batches", "1", "--time-budget-s", "100000",
                     "--freeze", "bn"])
    assert rc == 0
    lrs = [float(line.split(" lr ")[1].split()[0]) for line in (out / "train.log").read_text().splitlines()
           if " lr " in line and "step" in line]
    assert lrs and lrs[-1] < 0.5e-4, lrs


def test_rescore_names_the_base_it_scored(tmp_path):
    from training.finetune import _base_onnx

    other = tmp_path / "older.pt"
    shutil.copyfile(train.REPO / "models" / "segment_sepunet.pt", other)
    path, label, spine_pass = _base_onnx(other, tmp_path)
    assert path is not None and "older.pt" in label and "spine pass off" in label and spine_pass is None
    path, label, spine_pass = _base_onnx(other, tmp_path, was_shipped=True)
    assert "spine pass on" in label and spine_pass is True
    assert _base_onnx(train.REPO / "models" / "segment_sepunet.pt", tmp_path)[0] is None


def test_rescore_refuses_a_folder_the_cell_would_refuse_or_a_record_it_cannot_card(tmp_path, capsys):
    """No fresh card for a folder whose hash files are gone or wrong (an interrupted run), and a record missing
    a field the card needs is refused before any scoring, both files left as they were."""
    from training.finetune import rescore

    out = _a_run(tmp_path)
    (out / "model.onnx.sha256").unlink()
    assert rescore(out) == 2 and "model.onnx.sha256" in capsys.readouterr().err
    (out / "model.onnx.sha256").write_text("0000  model.onnx\n")
    assert rescore(out) == 2 and "interrupted" in capsys.readouterr().err
    out = _a_run(tmp_path)
    facts = json.loads((out / "finetune.json").read_text())
    del facts["train_s"]
    (out / "finetune.json").write_text(json.dumps(facts))
    (out / "card.md").write_text("the old card")
    assert rescore(out) == 2 and "train_s" in capsys.readouterr().err  # before: KeyError after all the scoring
    assert json.loads((out / "finetune.json").read_text()) == facts and (out / "card.md").read_text() == "the old card"


def test_rescore_refuses_before_figures_of_another_strip_network(tmp_path, capsys):
    """The 'before' column was scored with the strip network the checkout shipped then; one it no longer
    ships would score another model under the same label."""
    from training.finetune import rescore

    out = _a_run(tmp_path)
    facts = json.loads((out / "finetune.json").read_text())
    for group in facts["before"].values():
        group["summary"]["spine_model"]["sha256"] = "cd" * 32
    (out / "finetune.json").write_text(json.dumps(facts))
    assert rescore(out) == 2 and "cdcdcdcdcdcd" in capsys.readouterr().err


def test_a_stopped_finetune_leaves_no_temporary_folder(tmp_path, tiny_plant):
    """SIGTERM (kill, timeout, systemd) ends the run as Ctrl-C does: its temporary work folder is removed."""
    import os
    import signal
    import subprocess
    import sys
    import time

    scratch = tmp_path / "tmp"
    scratch.mkdir()
    env = {**os.environ, "TMPDIR": str(scratch), "PYTHONPATH": str(train.REPO)}
    proc = subprocess.Popen([sys.executable, "-m", "edge", "finetune", *map(str, tiny_plant), "--out",
                             str(tmp_path / "out"), "--minutes", "5", "--batch", "2", "--bn-batches", "1"],
                            env=env, cwd=train.REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 120
        while not any(scratch.glob("edge-finetune-*/run")):  # the training has begun in its folder
            assert proc.poll() is None and time.monotonic() < deadline, proc.stdout.read() if proc.poll() else "slow"
            time.sleep(0.2)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=60) == 128 + signal.SIGTERM
    finally:
        proc.kill()
    assert not list(scratch.glob("edge-finetune-*")) and not (tmp_path / "out" / "model.onnx.sha256").exists()
