"""MATLAB Image Labeler JSON -> truth/ PNG masks (the fine-tuning path)."""

from __future__ import annotations

import json
import shutil

import cv2
import numpy as np
import pytest

from edge.bundle import read_bundle
from training import labels


def test_one_based_square_is_rasterised_in_place(tmp_path):
    m = labels.rasterise([np.array([[2, 2], [5, 2], [5, 5], [2, 5]], float)], 8, 8)
    want = np.zeros((8, 8), np.uint8)
    want[1:5, 1:5] = 255
    assert np.array_equal(m, want)


def _contours_1based(mask: np.ndarray) -> list[list[list[float]]]:
    """Every outer contour (a damaged spine has several pieces) in MATLAB's 1-based pixels."""
    cs, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    return [(c[:, 0, :].astype(float) + 1.0).tolist() for c in cs if len(c) >= 3]


@pytest.mark.parametrize("layout", ["per_image", "ground_truth"])
def test_sample_labels_round_trip(tmp_path, sample_bundles, layout):
    """Polygons traced from a sample's truth convert back to (nearly) the same masks and a readable bundle."""
    src = sample_bundles[0]
    dst = tmp_path / "capture_0001"
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("truth"))
    truth = read_bundle(src).truth
    polys = {name: _contours_1based(truth[key]) for name, key in (("Carcass", "body"), ("Ribs", "ribs"), ("Spine", "spine"))}
    if layout == "per_image":
        doc = [{"imageFilename": "capture_0001/color.png",
                "labels": [{"name": n, "type": "polygon", "position": p} for n, ps in polys.items() for p in ps]}]
    else:
        doc = {"DataSource": ["capture_0001/color.png"], "LabelData": [dict(polys)]}
    (tmp_path / "labels.json").write_text(json.dumps(doc))
    assert labels.main([str(tmp_path / "labels.json")]) == 0
    got = read_bundle(dst).truth
    for key in ("body", "ribs", "spine"):
        inter = np.count_nonzero(got[key] & truth[key])
        union = np.count_nonzero(got[key] | truth[key])
        assert inter / union > 0.98, key
    # A second conversion would overwrite: refused unless forced.
    assert labels.main([str(tmp_path / "labels.json")]) == 2
    assert labels.main([str(tmp_path / "labels.json"), "--force"]) == 0


def test_missing_label_is_an_error(tmp_path):
    doc = {"imageFilename": "x/color.png", "labels": [{"name": "carcass", "position": [[1, 1], [5, 1], [5, 5]]}]}
    with pytest.raises(labels.LabelError, match="ribs"):
        labels.entries(doc)
    with pytest.raises(labels.LabelError, match="unknown label"):
        labels.entries({"imageFilename": "x.png", "labels": [{"name": "kidney", "position": [[1, 1], [2, 2], [3, 1]]}]})
