"""The shipped model loads only when its bytes are the recorded ones."""

from __future__ import annotations

import hashlib
import subprocess
import sys

import numpy as np
import pytest

from edge.errors import EdgeError
from edge.segment import Segmenter, SegmentError, default_model_path, load_default
from edge.segment.shipped import MODEL_SHA256

MAX_MODEL_BYTES = 20 * 1024 * 1024


def test_shipped_model_hash_is_recorded_and_small():
    path = default_model_path()
    data = path.read_bytes()
    assert hashlib.sha256(data).hexdigest() == MODEL_SHA256
    assert len(data) <= MAX_MODEL_BYTES
    assert not path.with_name(path.name + ".data").exists(), "weights must live inside the one .onnx file"


def test_load_default_reports_path_and_hash(segmenter):
    assert segmenter.sha256 == MODEL_SHA256
    assert segmenter.path == default_model_path()


@pytest.mark.parametrize("damage", ["flip_byte", "truncate", "append"])
def test_changed_model_is_refused(tmp_path, damage):
    data = bytearray(default_model_path().read_bytes())
    if damage == "flip_byte":
        data[len(data) // 2] ^= 0x01
    elif damage == "truncate":
        data = data[: len(data) - 1000]
    else:
        data += b"\0"
    bad = tmp_path / "model.onnx"
    bad.write_bytes(bytes(data))
    with pytest.raises(SegmentError) as err:
        Segmenter(bad, expected_sha256=MODEL_SHA256)
    assert err.value.code == "model_hash_mismatch"
    assert isinstance(err.value, EdgeError)


def test_missing_model(tmp_path):
    with pytest.raises(SegmentError) as err:
        Segmenter(tmp_path / "nope.onnx", expected_sha256=MODEL_SHA256)
    assert err.value.code == "model_missing"


def test_not_an_onnx_model(tmp_path):
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"not a model at all" * 10)
    digest = hashlib.sha256(junk.read_bytes()).hexdigest()
    with pytest.raises(SegmentError) as err:
        Segmenter(junk, expected_sha256=digest)
    assert err.value.code == "model_invalid"


def test_another_networks_onnx_is_refused_at_load_not_mid_cycle():
    """The strip network (two classes) given as the segment model: model_invalid when it loads (before, without
    the load's probe of the output, it loaded and failed inside the first segment call)."""
    strip = default_model_path().parent / "spine_strip.onnx"
    with pytest.raises(SegmentError) as err:
        Segmenter(strip, expected_sha256=hashlib.sha256(strip.read_bytes()).hexdigest(), spine_pass=False)
    assert err.value.code == "model_invalid" and "output" in err.value.message


def test_malformed_expected_hash_is_refused():
    with pytest.raises(SegmentError) as err:
        Segmenter(default_model_path(), expected_sha256="abc")
    assert err.value.code == "model_hash_mismatch"


def test_bad_image_is_refused(segmenter):
    for bad in (np.zeros((720, 1280), np.uint8), np.zeros((720, 1280, 3), np.float32), np.zeros((10, 10, 3), np.uint8),
                np.zeros((720, 4097, 3), np.uint8), None):  # too small, too large (the largest side)
        with pytest.raises(SegmentError) as err:
            segmenter.segment(bad)
        assert err.value.code == "image_invalid"


def test_runtime_never_imports_torch():
    code = (
        "import sys, numpy as np\n"
        "from edge.segment import load_default\n"
        "m = load_default().segment(np.full((720, 1280, 3), 128, np.uint8))\n"
        "assert set(m) == {'body', 'ribs', 'spine'}\n"
        "print('torch' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    assert out.stdout.strip() == "False"


def test_thread_setting_is_validated():
    with pytest.raises(ValueError):
        Segmenter(default_model_path(), intra_op_threads=0)
    assert load_default(intra_op_threads=1).intra_op_threads == 1
