"""Planner latency on truth masks: median of >= 20 runs at 1280x720 and 3840x2160.

Baselines in the same run: the source paper's whole vision step (4.2 s on an
i5 + GTX 1070, of which planning is a part) and this planner without its
bounding-box crop (every rule run over the full frame), to show what the
crop buys. Targets: <= 30 ms at 1280x720, <= 150 ms at 3840x2160 on 2 cores.

    python bench/plan.py [--runs 20] [--bundle docs/samples/sample_1]
"""

from __future__ import annotations

import argparse
from pathlib import Path
from unittest import mock

import cv2
import numpy as np

from edge.bundle import SPEC_SAMPLES_DIR, read_bundle
from edge.planner import lift_plan, plan_masks
from edge.planner import plan as plan_module

from timing import median_ms  # bench/timing.py (bench/ is on sys.path when run as a script)

PAPER_VISION_MS = 4200.0
TARGET_MS = {(1280, 720): 30.0, (3840, 2160): 150.0}


def scaled(bundle, size):
    if bundle.size == size:
        return bundle.truth, bundle.depth_mm, bundle.camera
    sx, sy = size[0] / bundle.size[0], size[1] / bundle.size[1]
    masks = {k: cv2.resize(bundle.truth[k].astype(np.uint8), size, interpolation=cv2.INTER_NEAREST) > 0
             for k in ("body", "ribs", "spine")}
    depth = cv2.resize(bundle.depth_mm, size, interpolation=cv2.INTER_NEAREST)
    c = bundle.camera
    from dataclasses import replace

    cam = replace(c, width=size[0], height=size[1], fx=c.fx * sx, fy=c.fy * sy, cx=c.cx * sx, cy=c.cy * sy)
    return masks, depth, cam


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--bundle", default=str(SPEC_SAMPLES_DIR / "sample_1"))
    args = ap.parse_args()
    bundle = read_bundle(args.bundle)
    rows = []
    for size in ((1280, 720), (3840, 2160)):
        m, depth, cam = scaled(bundle, size)
        plan = lambda: plan_masks(m["body"], m["ribs"], m["spine"])  # noqa: E731
        pixel = plan()
        lift = lambda: lift_plan(pixel, depth, cam, bundle.T_base_camera, body=m["body"])  # noqa: E731
        both = lambda: lift_plan(plan(), depth, cam, bundle.T_base_camera, body=m["body"])  # noqa: E731
        t_plan, t_lift, t_both = median_ms(plan, args.runs), median_ms(lift, args.runs), median_ms(both, args.runs)
        h, w = depth.shape
        with mock.patch.object(plan_module, "_crop_box", lambda *a: (0, 0, w, h)):
            t_nocrop = median_ms(lambda: lift_plan(plan(), depth, cam, bundle.T_base_camera, body=m["body"]), args.runs)
        rows.append((size, t_plan, t_lift, t_both, t_nocrop))
    print(f"planner latency, median of {args.runs} runs, truth masks of {Path(args.bundle).name}")
    print(f"{'size':>11} | {'plan ms':>8} | {'lift ms':>8} | {'plan+lift':>9} | {'no crop':>8} | {'target':>6} | {'paper vision':>12} | verdict")
    print("-" * 92)
    for (w, h), tp, tl, tb, tn in rows:
        target = TARGET_MS[(w, h)]
        print(f"{w:>5}x{h:<5} | {tp:8.1f} | {tl:8.1f} | {tb:9.1f} | {tn:8.1f} | {target:6.0f} | {PAPER_VISION_MS:12.0f} | "
              f"{'meets' if tb <= target else 'MISSES'} target, {PAPER_VISION_MS / tb:.0f}x under the paper's vision step")


if __name__ == "__main__":
    main()
