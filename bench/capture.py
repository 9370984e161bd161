"""Depth averaging time for N = 10 frames at 3840x2160 and 1280x720 (medians).

Baseline in the same run: the plain definition with np.nanmedian
(``average_depth_reference``, what the first version of averaging.py did);
the fast version is checked to give the identical image. Also timed: writing
the bundle (colour + depth PNG, fsync, rename), the other per-capture cost
on the cell PC. Target: averaging <= 150 ms at 4K on 2 cores; the 10 frames
themselves take 333 ms (NFOV, 30 fps) to 667 ms (WFOV unbinned, 15 fps).

    python bench/capture.py [--runs 15] [--baseline-runs 3] [--quick]
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from edge.bundle import CameraIntrinsics, FrameBundle, write_bundle
from edge.camera import averaging
from edge.camera.averaging import average_depth, average_depth_reference

TARGET_4K_MS = 150.0
SIZES = ((3840, 2160), (1280, 720))


def kinect_like_frames(w: int, h: int, n: int = 10, seed: int = 0) -> np.ndarray:
    """A dome on a table at 1.0-1.2 m: 3 mm noise, 2 % flying pixels at edges, a hole."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    r2 = ((xx - w / 2) / (0.3 * w)) ** 2 + ((yy - h / 2) / (0.3 * h)) ** 2
    truth = np.where(r2 < 1, 1020 + 60 * r2, 1150).astype(np.float32)
    noise = rng.standard_normal((n, h, w), dtype=np.float32)
    noise *= 3.0
    noise += truth
    frames = np.rint(noise).astype(np.uint16)
    fly = rng.random((n, h, w), dtype=np.float32) < 0.02
    frames[fly] = rng.integers(1020, 1150, int(fly.sum()), dtype=np.uint16)
    frames[:, : h // 8, : w // 8] = 0  # multipath hole
    frames[rng.random((n, h, w), dtype=np.float32) < 0.01] = 0  # scattered dropouts
    return frames


def median_ms(fn, runs: int, warmup: bool = True) -> tuple[float, float]:
    """Median wall and CPU (this process) milliseconds; CPU time is less
    sensitive to other programs on a shared machine."""
    if warmup:
        fn()
    wall, cpu = [], []
    for _ in range(runs):
        c, t = time.process_time(), time.perf_counter()
        fn()
        wall.append((time.perf_counter() - t) * 1e3)
        cpu.append((time.process_time() - c) * 1e3)
    return statistics.median(wall), statistics.median(cpu)


def bundle_write_ms(frames: np.ndarray, depth: np.ndarray, runs: int) -> float:
    n, h, w = frames.shape
    color = np.full((h, w, 3), 128, np.uint8)
    color[depth > 0] = (60, 70, 170)
    cam = CameraIntrinsics(w, h, 0.47 * w, 0.47 * w, w / 2, h / 2)
    b = FrameBundle(color, depth, cam, np.eye(4), {"bench": True})
    root = Path(tempfile.mkdtemp(prefix="bench-capture-"))
    try:
        count = iter(range(10 ** 6))
        return median_ms(lambda: write_bundle(b, root / str(next(count))), runs, warmup=False)[0]
    finally:
        shutil.rmtree(root, ignore_errors=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=15)
    ap.add_argument("--baseline-runs", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="3 runs each, 1 baseline run")
    args = ap.parse_args()
    runs, base_runs = (3, 1) if args.quick else (args.runs, args.baseline_runs)

    print(f"depth averaging, N = 10 frames, {os.cpu_count()} CPU(s), tile {averaging.TILE_PX} px, "
          f"median of {runs} runs (baseline {base_runs}); load average {os.getloadavg()[0]:.1f} at start")
    print(f"{'size':>10} | {'what':<36} | {'wall ms':>8} | {'cpu ms':>8} | {'vs baseline':>11}")
    print("-" * 87)
    for w, h in SIZES:
        frames = kinect_like_frames(w, h)
        base_out = average_depth_reference(frames)
        base = median_ms(lambda: average_depth_reference(frames), base_runs, warmup=False)
        rows = [("baseline: np.nanmedian definition", base)]
        for workers in (1, 2):
            out = average_depth(frames, workers=workers)
            if not np.array_equal(out, base_out):
                raise SystemExit(f"fast averaging differs from the baseline at {w}x{h} (workers={workers})")
            label = "sorting network, 1 thread (default)" if workers == 1 else "sorting network, 2 threads"
            rows.append((label, median_ms(lambda: average_depth(frames, workers=workers), runs)))
        for what, (wall, cpu) in rows:
            print(f"{w}x{h:<5} | {what:<36} | {wall:8.1f} | {cpu:8.1f} | {base[0] / wall:10.1f}x")
        print(f"{w}x{h:<5} | {'(write_bundle colour+depth PNG)':<36} | "
              f"{bundle_write_ms(frames, base_out, max(1, runs // 5)):8.1f} |")
        if (w, h) == (3840, 2160):
            default = rows[1][1][0]
            verdict = "meets" if default <= TARGET_4K_MS else "MISSES"
            print(f"{'':>10} | target <= {TARGET_4K_MS:.0f} ms at 4K: {verdict} (default {default:.1f} ms wall); "
                  "outputs identical to the baseline")
        print("-" * 87)
    print(f"load average {os.getloadavg()[0]:.1f} at the end (2 cores: above ~1 means others were running)")


if __name__ == "__main__":
    main()
