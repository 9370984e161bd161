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
