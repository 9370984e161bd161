"""Export a trained checkpoint to one self-contained ONNX file.

The exported graph takes the colour image as float32 NCHW **BGR in 0..255**
(any height and width that are multiples of 16) and returns float32 logits
(N, 4, H/2, W/2) for background, carcass, ribs, spine: normalisation is inside
the graph, so the runtime only resizes and casts.

    python -m training.export CHECKPOINT.pt models/segment_sepunet.onnx
    python -m training.export models/spine_strip.pt models/spine_strip.onnx   (the strip network)

The decoder's upsampling is exported as a constant factor of two (SepUNet.upsample_by_two),
the same interpolation at those sizes, which onnxruntime runs in its blocked layout.

Writes the weights inside the file (``external_data=False``: one file ships),
checks it with onnx.checker, compares onnxruntime's output against torch on a
random input, and rewrites ``edge/segment/shipped.py`` with the file name and
SHA-256 when ``--record`` is given.
"""

from __future__ import annotations

import argparse
import hashlib
import sys
from pathlib import Path

import numpy as np
import torch
from torch import nn

from training import nets

REPO = Path(__file__).resolve().parents[1]
SHIPPED_PY = REPO / "edge" / "segment" / "shipped.py"

# Per-channel BGR statistics used to normalise the input (fixed, not fitted:
# the synthetic colours are randomised, so data statistics would mean little).
MEAN_BGR = (127.5, 127.5, 127.5)
STD_BGR = (64.0, 64.0, 64.0)


class Normalised(nn.Module):
    """Wraps a network so that the graph takes raw BGR 0..255."""

    def __init__(self, net: nn.Module):
        super().__init__()
        self.net = net
        self.register_buffer("mean", torch.tensor(MEAN_BGR).view(1, 3, 1, 1))
        self.register_buffer("inv_std", 1.0 / torch.tensor(STD_BGR).view(1, 3, 1, 1))

    def forward(self, bgr: torch.Tensor) -> torch.Tensor:
        return self.net((bgr - self.mean) * self.inv_std)


def normalise(bgr: torch.Tensor) -> torch.Tensor:
    """The same normalisation for training (input already float 0..255)."""
    mean = torch.tensor(MEAN_BGR, device=bgr.device).view(1, 3, 1, 1)
    std = torch.tensor(STD_BGR, device=bgr.device).view(1, 3, 1, 1)
    return (bgr - mean) / std


def load_checkpoint(path: Path) -> tuple[nn.Module, dict]:
    """The network in eval mode and the checkpoint: a segment network's (``network`` named) or the
    spine pass's strip network's (training.strip: ``widths``, two classes)."""
    ckpt = torch.load(path, map_location="cpu", weights_only=False)
    if "network" not in ckpt and "widths" in ckpt:
        ckpt = {**ckpt, "network": "sepunet (strip)"}
        net = nets.SepUNet(widths=tuple(ckpt["widths"]), num_classes=2)
    else:
        net = nets.build(ckpt["network"])
    net.load_state_dict(ckpt["model"])
    net.eval()
    return net, ckpt


def export(net: nn.Module, out: Path, *, height: int = 288, width: int = 512) -> None:
    if height % 16 or width % 16:
        raise ValueError(f"export size {width}x{height}: sides must be multiples of 16")
    model = Normalised(net).eval()
    by_two = {m: m.upsample_by_two for m in model.modules() if hasattr(m, "upsample_by_two")}
    for m in by_two:
        m.upsample_by_two = True
    try:
        _export(model, out, height, width)
    finally:
        for m, was in by_two.items():
            m.upsample_by_two = was


def _export(model: nn.Module, out: Path, height: int, width: int) -> None:
    example = torch.rand(1, 3, height, width) * 255.0
    out.parent.mkdir(parents=True, exist_ok=True)
    dims = {"bgr": {2: torch.export.Dim("height", min=64, max=2176), 3: torch.export.Dim("width", min=64, max=3840)}}
    torch.onnx.export(
        model,
        (example,),
        str(out),
        input_names=["bgr"],
        output_names=["logits"],
        dynamic_shapes=dims,
        opset_version=18,
        external_data=False,
        dynamo=True,
    )
    data = out.with_name(out.name + ".data")
    if data.exists():
        raise RuntimeError(f"exporter wrote external data {data}; the shipped model must be one file")


def check(net: nn.Module, path: Path) -> float:
    """Largest absolute difference between torch and onnxruntime logits."""
    import onnx
    import onnxruntime as ort

    onnx.checker.check_model(str(path))
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    worst = 0.0
    for h, w in ((288, 512), (384, 512)):
        x = torch.rand(1, 3, h, w) * 255.0
        with torch.no_grad():
            ref = Normalised(net).eval()(x).numpy()
        got = sess.run(None, {"bgr": x.numpy()})[0]
        if got.shape != ref.shape:
            raise RuntimeError(f"onnx output shape {got.shape} != torch {ref.shape}")
        worst = max(worst, float(np.abs(got - ref).max()))
    return worst


def set_metadata(path: Path, key: str, value: str | None) -> None:
    """``key`` in the ONNX file's metadata_props set to ``value`` (None: removed); the graph is kept as it is."""
    import onnx

    model = onnx.load(str(path))
    kept = [p for p in model.metadata_props if p.key != key]
    del model.metadata_props[:]
    model.metadata_props.extend(kept)
    if value is not None:
        model.metadata_props.add(key=key, value=value)
    onnx.save(model, str(path))


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def record(path: Path, kind: str = "MODEL") -> str:
    """Write ``path``'s name and SHA-256 into edge/segment/shipped.py as ``{kind}_FILE`` / ``{kind}_SHA256``
    (MODEL: the segment network, SPINE: the spine pass's), keeping the other model's lines."""
    digest = sha256(path)
    names = {}
    if SHIPPED_PY.exists():
        for line in SHIPPED_PY.read_text().splitlines():
            key, sep, value = line.partition(" = ")
            if sep and key.isidentifier() and key.isupper():
                names[key] = value.strip().strip('"')
    names[f"{kind}_FILE"], names[f"{kind}_SHA256"] = path.name, digest
    body = "".join(f'{k} = "{v}"\n' for k, v in names.items())
    SHIPPED_PY.write_text('"""The shipped models: written by training.export.record (`--record`, `make train-spine`)."""\n\n' + body)
    return digest


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("checkpoint", type=Path)
    p.add_argument("out", type=Path)
    p.add_argument("--record", action="store_true", help="record file name and SHA-256 in edge/segment/shipped.py")
    args = p.parse_args(argv)
    net, ckpt = load_checkpoint(args.checkpoint)
    export(net, args.out)
    diff = check(net, args.out)
    size_mb = args.out.stat().st_size / 1e6
    print(f"exported {args.out} ({size_mb:.2f} MB, network {ckpt['network']}, step {ckpt.get('step')}), max |onnx - torch| = {diff:.2e}")
    if diff > 1e-3:
        print("onnx output differs from torch", file=sys.stderr)
        return 1
    if size_mb > 20:
        print("model over 20 MB", file=sys.stderr)
        return 1
    if args.record:
        kind = "SPINE" if "widths" in ckpt else "MODEL"
        print(f"sha256 {record(args.out, kind)} recorded in {SHIPPED_PY.relative_to(REPO)} as {kind}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
