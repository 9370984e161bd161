"""Architecture comparison for the model card: SepUNet against the paper's DeepLab v3+ / ResNet-18.

For each network: parameters, onnxruntime latency (2 threads, ORT_ENABLE_ALL,
median of 20) at 256x256 and 512x288, training throughput at 512x288, and
the validation IoU after the same short wall-clock training budget on the
same cache, seed and augmentation (the networks differ ~10x in speed, so an
equal-time budget is the comparison that matters on this hardware).

    python -m training.compare --out data/compare [--budget-s 300]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

from training import losses, nets, train
from training.export import export


def ort_latency_ms(path: Path, h: int, w: int, runs: int = 20) -> float:
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    so.intra_op_num_threads = 2
    so.inter_op_num_threads = 1
    sess = ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])
    x = (np.random.default_rng(0).random((1, 3, h, w)) * 255).astype(np.float32)
    for _ in range(3):
        sess.run(None, {"bgr": x})
    ts = []
    for _ in range(runs):
        t = time.perf_counter()
        sess.run(None, {"bgr": x})
        ts.append((time.perf_counter() - t) * 1e3)
    return statistics.median(ts)


def train_rate(name: str, batch: int = 8, steps: int = 4) -> float:
    torch.manual_seed(0)
    m = nets.build(name).to(memory_format=torch.channels_last)
    opt = torch.optim.AdamW(m.parameters(), 1e-3)
    x = (torch.rand(batch, 3, 288, 512) * 255).contiguous(memory_format=torch.channels_last)
    lab = torch.randint(0, 4, (batch, 288, 512))
    ts = []
    for _ in range(steps):
        t = time.perf_counter()
        loss = losses.ce_dice(m(x), lab)
        opt.zero_grad()
        loss.backward()
        opt.step()
        ts.append(time.perf_counter() - t)
    return batch / min(ts[1:])


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("data/compare"))
    p.add_argument("--budget-s", type=float, default=300.0, help="training wall-clock budget per network")
    p.add_argument("--steps", type=int, default=0,
                   help="train each network for this many steps of 8 instead (equal data; use on a shared, busy machine)")
    p.add_argument("--scenes", type=int, default=1000)
    p.add_argument("--networks", nargs="*", default=["sepunet", "deeplabv3plus_r18"])
    p.add_argument("--skip-training", action="store_true")
    args = p.parse_args(argv)
    torch.set_num_threads(2)
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    for name in args.networks:
        torch.manual_seed(0)
        net = nets.build(name).eval()
        onnx_path = args.out / f"{name}.onnx"
        export(net, onnx_path)
        row = {
            "network": name,
            "parameters": nets.count_parameters(net),
            "onnx_mb": round(onnx_path.stat().st_size / 1e6, 2),
            "ort_ms_256x256": round(ort_latency_ms(onnx_path, 256, 256), 1),
            "ort_ms_512x288": round(ort_latency_ms(onnx_path, 288, 512), 1),
            "train_img_s_512x288": round(train_rate(name), 2),
        }
        if not args.skip_training:
            run = args.out / f"run_{name}"
            budget = ["--steps", str(args.steps)] if args.steps else ["--steps", "100000", "--time-budget-s", str(args.budget_s)]
            t0 = time.monotonic()
            train.main(["--out", str(run), "--network", name, "--scenes", str(args.scenes), *budget, "--warmup", "20",
                        "--low-res-frac", "0", "--val-every", "1000000", "--ckpt-every", "1000000"])
            row["train_wall_s"] = round(time.monotonic() - t0, 1)
            got = json.loads((run / "val_metrics.json").read_text())
            metrics = {c: got[c] for c in ("carcass", "ribs", "spine")}
            row["final_weights"] = got.get("chosen", "ema")
            ck = torch.load(run / "final.pt", map_location="cpu", weights_only=False)
            row.update(budget=f"{args.steps} steps x 8" if args.steps else f"{args.budget_s:.0f} s", steps=ck["step"], val_iou=metrics)
        rows.append(row)
        print(json.dumps(row), flush=True)
    (args.out / "compare.json").write_text(json.dumps(rows, indent=1))
    print(f"{'network':<20}{'params':>11}{'MB':>7}{'ms 256²':>9}{'ms 512x288':>12}{'train img/s':>13}  short-budget val IoU")
    for r in rows:
        iou = r.get("val_iou")
        iou_s = " ".join(f"{k} {v * 100:.1f}" for k, v in iou.items()) if iou else "-"
        print(f"{r['network']:<20}{r['parameters']:>11,}{r['onnx_mb']:>7}{r['ort_ms_256x256']:>9}{r['ort_ms_512x288']:>12}"
              f"{r['train_img_s_512x288']:>13}  {iou_s} ({r.get('steps', '-')} steps)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
