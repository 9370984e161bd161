"""Segmentation latency: preprocess + inference + postprocess, median of >= 20 runs.

At 1280x720 and 3840x2160 colour input (a sample bundle's image and depth,
resized, its camera scaled), on the shipped model with 2 intra-op threads,
the cell's default path: edges refined, the body from the depth
(edge.segment.height), one mirrored pass over the ribs' and spine's window
(flips 2) and the spine pass (edge.segment.spine_pass). Baselines in the same
table: the source paper's 7.8 s per image (DeepLab v3+ on ResNet-18,
256x256), the default without the spine pass, that without the mirrored pass
(flips 1), that without the depth, and without the depth nor the edge
refinement (edge.segment.refine), the default with 4 flips (all these
interleaved run by run, so that a shared machine's load falls on each alike),
and the stages apart (locate pass, segment pass) so the split is visible.
Targets: <= 40 ms at 1280x720, <= 120 ms at 3840x2160.

    python bench/segment.py [--runs 20] [--threads 2] [--model ONNX] [--bundle docs/samples/sample_1]
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import cv2
import numpy as np

from edge.bundle import SPEC_SAMPLES_DIR, read_bundle
from edge.segment import Segmenter, load_default
from edge.segment import preprocess as pp

from _timing import median_ms, medians_ms  # bench/_timing.py (bench/ is on sys.path when run as a script)

PAPER_MS = 7800.0
TARGET_MS = {(1280, 720): 40.0, (3840, 2160): 120.0}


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
    seg, no_spine = make(), make(spine_pass=False)
    one, plain, four = make(flips=1, spine_pass=False), make(refine_edges=False, flips=1, spine_pass=False), make(flips=4)
    bundle = read_bundle(args.bundle, with_truth=False)
    base, cam0 = bundle.color_bgr, bundle.camera
    spine = (f"spine pass {seg.spine_path.name}" if seg.spine_path is not None
             else "spine pass off (spine_pass = \"auto\" with a model other than the shipped one): the segment and "
                  "no-spine columns are the same configuration")
    print(f"model {seg.path.name} sha256 {seg.sha256[:12]}, {spine}, {args.threads} intra-op threads, "
          f"median of {runs} runs")
    print(f"{'input':<11}{'segment ms':>12}{'no spine':>10}{'1 flip':>8}{'no depth':>10}{'unrefined':>11}{'4 flips':>9}{'locate ms':>11}{'crop ms':>9}"
          f"{'paper ms':>10}{'speed-up':>10}{'target':>10}")
    ok = True
    cpu_rows: list[str] = []
    for size in ((1280, 720), (3840, 2160)):
        img = cv2.resize(base, size, interpolation=cv2.INTER_CUBIC)
        depth = cv2.resize(bundle.depth_mm, size, interpolation=cv2.INTER_NEAREST)
        cam = _scaled(cam0, size)
        ms = medians_ms({"total": lambda: seg.segment(img, depth, cam), "no_spine": lambda: no_spine.segment(img, depth, cam),
                         "one": lambda: one.segment(img, depth, cam),
                         "no_depth": lambda: one.segment(img), "unrefined": lambda: plain.segment(img),
                         "four": lambda: four.segment(img, depth, cam)}, runs, warmups=2)
        total, no_depth, unrefined = ms["total"], ms["no_depth"], ms["unrefined"]
        # CPU of the process (all threads): what the depth adds is single-threaded numpy/OpenCV work, so
        # its CPU is the wall time it adds on a free machine, which a loaded one inflates far less
        cpu = medians_ms({"total": lambda: one.segment(img, depth, cam), "no_depth": lambda: one.segment(img)},
                         runs, warmups=1, clock=time.process_time)
        cpu_rows.append(f"{size[0]}x{size[1]} (1 flip): CPU {cpu['total']:.1f} ms with the depth, {cpu['no_depth']:.1f} ms "
                        f"without (+{cpu['total'] - cpu['no_depth']:.1f} ms)")
        lw, lh = pp.locate_size(*size)
        x_loc = pp.to_input(pp.resize(img, (lw, lh)))
        locate = median_ms(lambda: seg._run(x_loc), runs, warmups=2)
        x_crop = np.zeros((1, 3, pp.SEGMENT_SIZE[1], pp.SEGMENT_SIZE[0]), np.float32)
        crop = median_ms(lambda: seg._run(x_crop), runs, warmups=2)
        target = TARGET_MS.get(size)
        verdict = "" if target is None else (f"<= {target:.0f} " + ("ok" if total <= target else "MISSED"))
        ok &= target is None or total <= target
        print(f"{size[0]}x{size[1]:<6}{total:>12.1f}{ms['no_spine']:>10.1f}{ms['one']:>8.1f}{no_depth:>10.1f}{unrefined:>11.1f}{ms['four']:>9.1f}{locate:>11.1f}{crop:>9.1f}"
              f"{PAPER_MS:>10.0f}{PAPER_MS / total:>9.0f}x{verdict:>10}")
    print("segment = both passes, the mirrored pass over the ribs' and spine's window, the spine pass and the "
          "pre/post-processing, edges refined and the body from the depth (the cell's default, [segmenter] flips = 2, "
          "spine_pass = \"auto\", on with the shipped model); no spine = the default without the spine pass; 1 flip = that without the mirrored pass "
          "too; no depth = 1 flip from the colour image alone; unrefined = 1 flip with neither "
          "depth nor refinement; 4 flips = the default with three mirrored passes; locate/crop = onnxruntime alone "
          "for each pass")
    print("; ".join(cpu_rows))
    return 0 if ok else 1


def _scaled(cam, size: tuple[int, int]):
    """The camera's intrinsics for the image resized to size (pixel-centre convention)."""
    sx, sy = size[0] / cam.width, size[1] / cam.height
    return dataclasses.replace(cam, width=size[0], height=size[1], fx=cam.fx * sx, fy=cam.fy * sy,
                               cx=(cam.cx + 0.5) * sx - 0.5, cy=(cam.cy + 0.5) * sy - 0.5)


if __name__ == "__main__":
    raise SystemExit(main())
