"""The spine's ends carried on by a plant's length (edge.segment.spine_ends), as the model file records it."""

from __future__ import annotations

import math
import shutil

import numpy as np
import pytest

from edge.bundle import CameraIntrinsics
from edge.segment import SegmentError, Segmenter, default_model_path, load_default
from edge.segment import preprocess as pp
from edge.segment.spine_ends import METADATA_KEY, extend_spine_ends

ANGLE_DEG = 10.0
FOCAL_PX = 500.0


def _camera(h: int, w: int, fx: float = FOCAL_PX, fy: float = FOCAL_PX) -> CameraIntrinsics:
    return CameraIntrinsics(width=w, height=h, fx=fx, fy=fy, cx=w / 2, cy=h / 2)


def _carcass(h=240, w=480, band_len=240, band_w=16, angle_deg=ANGLE_DEG):
    """Carcass everywhere but a 10 px rim, a straight band tilted by ``angle_deg`` through the middle."""
    labels = np.zeros((h, w), np.uint8)
    labels[10:-10, 10:-10] = pp.LABEL_CARCASS
    yy, xx = np.mgrid[0:h, 0:w].astype(float)
    a = math.radians(angle_deg)
    u = (xx - w / 2) * math.cos(a) + (yy - h / 2) * math.sin(a)
    v = -(xx - w / 2) * math.sin(a) + (yy - h / 2) * math.cos(a)
    labels[(np.abs(u) <= band_len / 2) & (np.abs(v) <= band_w / 2)] = pp.LABEL_SPINE
    return labels, u, v


def _extent(labels, u):
    s = labels == pp.LABEL_SPINE
    return float(u[s].min()), float(u[s].max())


@pytest.mark.parametrize("depth_mm, angle_deg, fy", [(1000, 10, FOCAL_PX), (2000, 10, FOCAL_PX), (1000, -35, FOCAL_PX),
                                                   (1000, 40, FOCAL_PX), (1000, 10, 3 * FOCAL_PX)])
def test_each_end_moves_along_the_axis_by_the_length_at_the_spines_depth(depth_mm, angle_deg, fy):
    labels, u, v = _carcass(angle_deg=angle_deg)
    depth = np.full(labels.shape, depth_mm, np.uint16)
    out = extend_spine_ends(labels, 8.0, depth, _camera(*labels.shape, fy=fy))
    slide_px = 8.0 * (FOCAL_PX + fy) / 2 / depth_mm  # 4 px at 1 m, 2 px at 2 m; the mean focal length
    (lo0, hi0), (lo1, hi1) = _extent(labels, u), _extent(out, u)
    assert hi1 - hi0 == pytest.approx(slide_px, abs=0.8) and lo0 - lo1 == pytest.approx(slide_px, abs=0.8)
    grown = np.count_nonzero(out == pp.LABEL_SPINE) - np.count_nonzero(labels == pp.LABEL_SPINE)
    assert grown == pytest.approx(2 * slide_px * 16, rel=0.35)  # the band's own width at both ends, no wider
    changed = out != labels
    assert np.all(labels[changed] == pp.LABEL_CARCASS) and np.all(out[changed] == pp.LABEL_SPINE)
    assert np.all(np.abs(v[changed]) <= 8.75)  # along the band's own axis, not off it


def test_never_onto_the_ribs_nor_off_the_body():
    labels, u, v = _carcass(band_len=440)  # its ends at the body's rim
    labels[(u > 150) & (labels == pp.LABEL_CARCASS) & (np.abs(v) < 30)] = pp.LABEL_RIBS  # ribs across one end
    out = extend_spine_ends(labels, 10.0, np.full(labels.shape, 1000, np.uint16), _camera(*labels.shape))
    assert np.array_equal(out == pp.LABEL_RIBS, labels == pp.LABEL_RIBS)
    assert np.array_equal(out == pp.LABEL_BACKGROUND, labels == pp.LABEL_BACKGROUND)
    assert np.any(out != labels)  # the other end, inside the body, moved


def test_the_slide_stops_at_the_first_pixel_that_is_not_carcass():
    """Ribs or background across an end stop the band there: it never continues on the far side."""
    for across in (pp.LABEL_RIBS, pp.LABEL_BACKGROUND):
        labels, u, v = _carcass()
        labels[(u > 121.5) & (u < 124.5)] = across  # a 3 px strip just past the anterior end (at u = 120)
        out = extend_spine_ends(labels, 16.0, np.full(labels.shape, 1000, np.uint16), _camera(*labels.shape))
        assert not np.any((out == pp.LABEL_SPINE) & (u > 124)), across
        assert np.any((out == pp.LABEL_SPINE) & (u < -121))  # the other end moved its 8 px


def test_no_slide_where_the_depth_would_make_it_longer_than_any_carcass_could_need():
    labels, _, _ = _carcass()
    cam = _camera(*labels.shape, fx=2000.0, fy=2000.0)
    near = np.full(labels.shape, 300, np.uint16)  # 30 mm at 0.3 m: 200 px, past MAX_SLIDE_PX
    assert extend_spine_ends(labels, 30.0, near, cam) is labels
    assert extend_spine_ends(labels, 10.0, near, cam) is not labels  # 67 px: within


def test_a_chip_beside_the_band_is_no_end():
    labels, u, v = _carcass()
    chip = (np.abs(u - 170) <= 2) & (np.abs(v + 60) <= 2)
    labels[chip] = pp.LABEL_SPINE
    out = extend_spine_ends(labels, 8.0, np.full(labels.shape, 1000, np.uint16), _camera(*labels.shape))
    near_chip = (np.abs(u - 170) <= 12) & (np.abs(v + 60) <= 12)
    assert np.array_equal(out[near_chip], labels[near_chip])  # not grown: the band's axis and ends are the band's
    band = np.abs(v) <= 8
    assert _extent(np.where(band, out, 0), u)[1] == pytest.approx(120 + 4, abs=0.8)


def test_nothing_moves_without_a_length_or_a_depth_to_size_it():
    labels, _, _ = _carcass()
    cam = _camera(*labels.shape)
    assert extend_spine_ends(labels, 0.0, np.full(labels.shape, 1000, np.uint16), cam) is labels
    assert extend_spine_ends(labels, 8.0, None, None) is labels
    assert extend_spine_ends(labels, 8.0, np.zeros(labels.shape, np.uint16), cam) is labels  # no depth measured
    none = np.where(labels == pp.LABEL_SPINE, pp.LABEL_CARCASS, labels).astype(np.uint8)
    assert extend_spine_ends(none, 8.0, np.full(labels.shape, 1000, np.uint16), cam) is none


def _with_metadata(data: bytes, key: str, value: str) -> bytes:
    """An ONNX file with one more metadata_props entry (ModelProto field 14, a StringStringEntryProto of key
    = 1, value = 2), appended as protobuf allows for a repeated field: no onnx package needed here."""
    def field(number: int, payload: bytes) -> bytes:
        n, size = len(payload), b""
        while True:
            size += bytes([(n & 0x7F) | (0x80 if n > 0x7F else 0)])
            n >>= 7
            if not n:
                break
        return bytes([number << 3 | 2]) + size + payload

    return data + field(14, field(1, key.encode()) + field(2, value.encode()))


@pytest.fixture
def model_with(tmp_path):
    def make(value: str):
        path = tmp_path / f"model_{len(list(tmp_path.iterdir()))}.onnx"
        path.write_bytes(_with_metadata(default_model_path().read_bytes(), METADATA_KEY, value))
        return path
    return make


def test_the_segmenter_takes_the_length_the_model_file_records(model_with, sample_bundles):
    from edge.segment.evaluate import read_labelled

    assert load_default().spine_end_mm == 0.0  # the generic model records none
    seg = Segmenter(model_with("4"), min_confidence={}, spine_pass=True)
    assert seg.spine_end_mm == 4.0
    plain = Segmenter(model_with("4"), min_confidence={}, spine_pass=True, spine_end_mm=0.0)
    bundle = read_labelled(sample_bundles[0])
    moved, kept = seg.segment_bundle(bundle), plain.segment_bundle(bundle)
    assert np.array_equal(moved["body"], kept["body"]) and np.array_equal(moved["ribs"], kept["ribs"])
    assert np.all(moved["spine"] >= kept["spine"]) and 20 < np.count_nonzero(moved["spine"] & ~kept["spine"]) < 600
    # without depth a millimetre has no size: nothing moves
    assert np.array_equal(seg.segment(bundle.color_bgr)["spine"], plain.segment(bundle.color_bgr)["spine"])


@pytest.mark.parametrize("value", ["four", "-1", "31", "nan"])
def test_a_model_recording_a_length_that_is_none_is_refused_at_load(model_with, value):
    with pytest.raises(SegmentError) as e:
        Segmenter(model_with(value), spine_pass=False)
    assert e.value.code == "model_invalid" and METADATA_KEY in e.value.message


def test_a_model_recording_two_lengths_is_refused_at_load(tmp_path):
    twice = tmp_path / "twice.onnx"
    once = _with_metadata(default_model_path().read_bytes(), METADATA_KEY, "4")
    twice.write_bytes(_with_metadata(once, METADATA_KEY, "6"))  # onnxruntime would keep one, silently
    with pytest.raises(SegmentError) as e:
        Segmenter(twice, spine_pass=False)
    assert e.value.code == "model_invalid" and "more than once" in e.value.message


@pytest.mark.parametrize("value", [-0.5, 31.0, float("nan"), True])
def test_a_length_given_that_is_none_is_refused(value):
    with pytest.raises(ValueError, match="spine end extension"):
        Segmenter(default_model_path(), spine_pass=False, spine_end_mm=value)


def test_eval_model_reports_the_length_and_refuses_a_bad_one(sample_bundles, tmp_path, capsys):
    import json

    from edge.cli import main

    out = tmp_path / "e.json"
    assert main(["eval-model", "--bundles", str(sample_bundles[0]), "--quiet", "--spine-end-mm", "5",
                 "--json", str(out)]) == 0
    assert "spine ends carried on 5 mm" in capsys.readouterr().out
    assert json.loads(out.read_text())["spine_end_mm"] == 5.0
    assert main(["eval-model", "--bundles", str(sample_bundles[0]), "--quiet", "--spine-end-mm", "50"]) == 2
    assert "spine end extension" in capsys.readouterr().err
    # without depth nothing can be carried on: a length asked for is refused, a model's own is reported as none
    assert main(["eval-model", "--bundles", str(sample_bundles[0]), "--quiet", "--spine-end-mm", "5", "--no-depth"]) == 2
    assert "needs the depth" in capsys.readouterr().err
    model = tmp_path / "m.onnx"
    model.write_bytes(_with_metadata(default_model_path().read_bytes(), METADATA_KEY, "5"))
    assert main(["eval-model", "--bundles", str(sample_bundles[0]), "--quiet", "--model", str(model), "--no-depth",
                 "--json", str(out)]) == 0
    assert "spine ends carried on" not in capsys.readouterr().out and json.loads(out.read_text())["spine_end_mm"] == 0


def test_the_plan_and_the_cell_record_a_models_length(model_with, sample_bundles, tmp_path):
    from edge.cell.devices import MaskSource
    from edge.config import config_from_dict
    from edge.plan_cmd import plan_once
    from edge.segment.model_file import write_sidecar

    model = model_with("3")
    result = plan_once(str(sample_bundles[0]), None, str(model))[0]
    assert result["model"]["spine_end_mm"] == 3.0
    write_sidecar(model)
    src = MaskSource(config_from_dict({"segmenter": {"model_path": str(model)}}).segmenter)
    assert src.model["spine_end_mm"] == 3.0
    no_depth = MaskSource(config_from_dict({"segmenter": {"model_path": str(model), "use_depth": False}}).segmenter)
    assert "spine_end_mm" not in no_depth.model  # nothing is carried on without the depth: none recorded
    assert "spine_end_mm" not in plan_once(str(sample_bundles[0]), None, None)[0]["model"]
