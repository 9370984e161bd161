"""Segmentation latency: preprocess + inference + postprocess, median of >= 20 runs.

At 1280x720 and 3840x2160 colour input (a sample bundle's image, resized), on
the shipped model with 2 intra-op threads. Baselines in the same table: the
source paper's 7.8 s per image (DeepLab v3+ on ResNet-18, 256x256), and the
stages apart (locate pass, segment pass) so the split is visible, and the
same model without the edge refinement (edge.segment.refine), which the cell
runs by default. Target: <= 40 ms at 1280x720.

    python bench/segment.py [--runs 20] [--threads 2] [--model ONNX] [--bundle docs/samples/sample_1]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from edge.bundle import SPEC_SAMPLES_DIR
from edge.segment import Segmenter, load_default
from edge.segment import preprocess as pp

from timing import median_ms  # bench/timing.py (bench/ is on sys.path when run as a script)

PAPER_MS = 7800.0
TARGET_MS = {(1280, 720): 40.0}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=20)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--model", type=Path)
    p.add_argument("--bundle", type=Path, default=SPEC_SAMPLES_DIR / "sample_1")
    args = p.parse_args()
    runs = max(20, args.runs)
    make = ((lambda **kw: Segmenter(args.model, intra_op_threads=args.threads, **kw)) if args.model
            else (lambda **kw: load_default(intra_op_threads=args.threads, **kw)))
    seg, plain = make(), make(refine_edges=False)
    base = cv2.imread(str(args.bundle / "color.png"), cv2.IMREAD_COLOR)
    if base is None:
        raise SystemExit(f"cannot read {args.bundle / 'color.png'}")
    print(f"model {seg.path.name} sha256 {seg.sha256[:12]}, {args.threads} intra-op threads, median of {runs} runs")
    print(f"{'input':<11}{'segment ms':>12}{'unrefined':>11}{'locate ms':>11}{'crop ms':>9}{'paper ms':>10}"
          f"{'speed-up':>10}{'target':>9}")
    ok = True
    for size in ((1280, 720), (3840, 2160)):
        img = cv2.resize(base, size, interpolation=cv2.INTER_CUBIC)
        total = median_ms(lambda: seg.segment(img), runs, warmups=2)
        unrefined = median_ms(lambda: plain.segment(img), runs, warmups=2)
        lw, lh = pp.locate_size(*size)
        x_loc = pp.to_input(pp.resize(img, (lw, lh)))
        locate = median_ms(lambda: seg._run(x_loc), runs, warmups=2)
        x_crop = np.zeros((1, 3, pp.SEGMENT_SIZE[1], pp.SEGMENT_SIZE[0]), np.float32)
        crop = median_ms(lambda: seg._run(x_crop), runs, warmups=2)
        target = TARGET_MS.get(size)
        verdict = "" if target is None else (f"<= {target:.0f} " + ("ok" if total <= target else "MISSED"))
        ok &= target is None or total <= target
        print(f"{size[0]}x{size[1]:<6}{total:>12.1f}{unrefined:>11.1f}{locate:>11.1f}{crop:>9.1f}{PAPER_MS:>10.0f}{PAPER_MS / total:>9.0f}x{verdict:>9}")
    print("segment = both passes and the pre/post-processing, edges refined (the cell's default); unrefined = "
          "the same without the refinement; locate/crop = onnxruntime alone for each pass")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
