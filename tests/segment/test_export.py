"""The export (training/export.py): the decoder's upsampling becomes a constant factor of two, the same
numbers as the training graph's; needs torch and onnx (the train extra)."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="the train extra (torch) is not installed")
onnx = pytest.importorskip("onnx", reason="the train extra (onnx) is not installed")

import onnxruntime as ort  # noqa: E402
from onnx import numpy_helper  # noqa: E402

from training import export, nets  # noqa: E402


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    torch.manual_seed(3)
    net = nets.SepUNet().eval()
    with torch.no_grad():  # BatchNorm statistics away from 0/1, so a wrong interpolation shows
        for m in net.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.uniform_(-0.5, 0.5)
                m.running_var.uniform_(0.5, 2.0)
    path = tmp_path_factory.mktemp("export") / "net.onnx"
    export.export(net, path)
    return net, path


def test_every_upsampling_is_by_two_from_a_constant(exported):
    _, path = exported
    model = onnx.load(str(path))
    consts = {t.name: numpy_helper.to_array(t) for t in model.graph.initializer}
    consts.update({n.output[0]: numpy_helper.to_array(n.attribute[0].t) for n in model.graph.node if n.op_type == "Constant"})
    resizes = [n for n in model.graph.node if n.op_type == "Resize"]
    assert len(resizes) == 3  # the decoder's three
    for n in resizes:
        assert len(n.input) == 3 or n.input[3] == "", f"{n.name} takes its size from a tensor"
        assert consts[n.input[2]].tolist() == [1.0, 1.0, 2.0, 2.0]


@pytest.mark.parametrize("hw", [(288, 512), (224, 384), (96, 320), (64, 64)])
def test_the_graph_gives_the_training_networks_numbers(exported, hw):
    net, path = exported
    x = torch.rand(1, 3, *hw, generator=torch.Generator().manual_seed(hw[1])) * 255.0
    with torch.no_grad():
        ref = export.Normalised(net).eval()(x).numpy()  # upsampling to the skip's size, as in training
    got = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"]).run(None, {"bgr": x.numpy()})[0]
    assert got.shape == ref.shape == (1, nets.NUM_CLASSES, hw[0] // 2, hw[1] // 2)
    assert np.abs(got - ref).max() < 1e-4


def test_training_sizes_still_work_after_an_export(exported):
    net, _ = exported
    assert not any(getattr(m, "upsample_by_two", False) for m in net.modules())
    with torch.no_grad():
        out = net(torch.zeros(1, 3, 216, 384))  # the recipe's low-resolution phase: 216 is not a multiple of 16
    assert out.shape[-2:] == (108, 192)


def test_a_size_that_is_not_a_multiple_of_16_is_refused(tmp_path):
    with pytest.raises(ValueError, match="multiples of 16"):
        export.export(nets.SepUNet().eval(), tmp_path / "x.onnx", height=216, width=384)
    assert not (tmp_path / "x.onnx").exists()


def test_record_writes_the_files_own_hash_and_keeps_the_other_models(tmp_path, monkeypatch):
    """The runtime refuses any model whose bytes are not the recorded ones: a wrong record would refuse the
    model it was made for, or take another (before, nothing checked what record wrote)."""
    import hashlib
    import importlib.util

    from training import export

    shipped = tmp_path / "shipped.py"
    shipped.write_text('"""x"""\n\nMODEL_FILE = "segment_sepunet.onnx"\nMODEL_SHA256 = "' + "a" * 64 + '"\n')
    monkeypatch.setattr(export, "SHIPPED_PY", shipped)
    onnx = tmp_path / "strip.onnx"
    onnx.write_bytes(b"any bytes stand for the exported file")
    digest = export.record(onnx, "SPINE")
    assert digest == hashlib.sha256(onnx.read_bytes()).hexdigest()
    spec = importlib.util.spec_from_file_location("shipped_copy", shipped)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert (mod.SPINE_FILE, mod.SPINE_SHA256) == ("strip.onnx", digest)
    assert (mod.MODEL_FILE, mod.MODEL_SHA256) == ("segment_sepunet.onnx", "a" * 64)  # the other model's kept


@pytest.mark.parametrize("pair", [("segment_sepunet.pt", "segment_sepunet.onnx", 4, (288, 512)),
                                  ("spine_strip.pt", "spine_strip.onnx", 2, (96, 512))], ids=["segment", "strip"])
def test_each_shipped_onnx_file_is_its_shipped_weights(pair):
    """The fine-tuning starts from the .pt beside each shipped .onnx: the two must be one network's weights."""
    weights, graph, classes, (h, w) = pair
    net, _ = export.load_checkpoint(export.REPO / "models" / weights)
    sess = ort.InferenceSession(str(export.REPO / "models" / graph), providers=["CPUExecutionProvider"])
    x = torch.rand(1, 3, h, w, generator=torch.Generator().manual_seed(7)) * 255.0
    with torch.no_grad():
        want = export.Normalised(net).eval()(x).numpy()
    got = sess.run(None, {sess.get_inputs()[0].name: x.numpy()})[0]
    assert got.shape == (1, classes, h // 2, w // 2) and np.abs(got - want).max() < 1e-3
