"""`edge accuracy`: the source paper's checkerboard accuracy test, reproduced in simulation.

    edge accuracy [--json FILE] [--seed S] [--positions N] [--depth-offset-mm B] [--depth-scale K]

1. A simulated cell (true camera pose unknown to what follows) is calibrated
   by ``calibrate_captures`` from simulated captures of the tool-carried
   marker, exactly as ``edge calibrate`` does: the test uses that
   calibration, never the true transform.
2. A checkerboard lies on the table at heights that put the camera 1000,
   1040, ... 1200 mm away (6 sets). Each set: 10 raw depth frames with
   Kinect-like noise averaged by ``edge.camera.averaging.average_depth``,
   one noisy colour image; corners detected, lifted, mapped to the base
   frame with the calibration, compared with the true corner positions.
3. Mean and p95 error per height and overall, as in the paper's Figure 9.

Exit status: 0 when the overall mean is within the target (1.0 mm), 1 when
not, 3 when the calibration itself was refused.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from edge.argtypes import SEED, finite, int_in
from edge.files import output_file_refusal, write_json_atomic
from edge.geometry import invert_rigid, project, rigid_transform, rotation_xyz, transform

from .calibrate_cmd import calibrate_captures
from .handeye import CalibrationError, rotation_error_deg
from .marker import detect_corners, lift_corners
from .render import ColourNoise, DepthNoise
from .synthetic import CALIBRATION_BOARD, TABLE_BOARD, SimCell, T_base_marker, board_visible, calibration_positions, capture, make_cell, point_at_depth

DISTANCES_MM = tuple(range(1000, 1201, 40))
PAPER_MEAN_MM = 1.3
TARGET_MEAN_MM = 1.0
FRAMES = 10
MATCH_PX = 4.0  # a detected corner belongs to the true corner projecting within this


def measure_set(cell: SimCell, T_base_camera_cal: np.ndarray, distance_mm: float, rng: np.random.Generator,
                depth_noise: DepthNoise, colour_noise: ColourNoise) -> np.ndarray:
    """Errors (mm) of the corners of one board placed `distance_mm` from the camera."""
    board = TABLE_BOARD
    for _ in range(100):
        xy = cell.T_base_camera[:2, 3] + rng.uniform(-80.0, 80.0, 2)
        T_board = rigid_transform(rotation_xyz(0.0, 0.0, np.radians(rng.uniform(-20, 20))),
                                  point_at_depth(cell, xy, distance_mm))
        if board_visible(cell, board, T_board):
            break
    bundle = capture(cell, board, T_board, rng, FRAMES, depth_noise, colour_noise)
    px = detect_corners(bundle.color_bgr, board)
    if px is None:
        raise CalibrationError("marker_not_found", f"test board at {distance_mm:g} mm not detected")
    true_base = transform(T_board, board.corners_mm())
    true_px = project(transform(invert_rigid(cell.T_base_camera), true_base), cell.camera)
    d = np.linalg.norm(px[:, None, :] - true_px[None, :, :], axis=2)
    nearest = d.argmin(axis=1)
    matched = d[np.arange(len(px)), nearest] < MATCH_PX
    lifted = lift_corners(px, bundle.depth_mm, cell.camera)
    ok = matched & np.all(np.isfinite(lifted), axis=1)
    mapped = transform(T_base_camera_cal, lifted[ok])
    return np.linalg.norm(mapped - true_base[nearest[ok]], axis=1)


def run_test(seed: int = 1, n_positions: int = 12, depth_noise: DepthNoise = DepthNoise(),
             colour_noise: ColourNoise = ColourNoise(), distances_mm=DISTANCES_MM) -> dict:
    rng = np.random.default_rng(seed)
    cell = make_cell(rng)
    robot = calibration_positions(cell, n_positions, rng)
    captures = [(f"capture_{i:02d}", capture(cell, CALIBRATION_BOARD, T_base_marker(cell, p), rng, FRAMES,
                                             depth_noise, colour_noise)) for i, p in enumerate(robot)]
    # the offset is "measured once" (docs/CALIBRATION.md); here it is the simulation's value
    cal = calibrate_captures(captures, robot, cell.marker_offset_mm, CALIBRATION_BOARD)
    T = cal.fit.T_base_camera
    per_height, all_err = [], []
    for d in distances_mm:
        err = measure_set(cell, T, d, rng, depth_noise, colour_noise)
        all_err.append(err)
        per_height.append({"distance_mm": float(d), "mean_mm": _r(err.mean()), "p95_mm": _r(np.percentile(err, 95)),
                           "max_mm": _r(err.max()), "corners": int(err.size)})
    err = np.concatenate(all_err)
    return {
        "overall_mean_mm": _r(err.mean()),
        "overall_p95_mm": _r(np.percentile(err, 95)),
        "overall_max_mm": _r(err.max()),
        "corners": int(err.size),
        "per_height": per_height,
        "noise_model": depth_noise.describe() + "; " + colour_noise.describe() + f"; {FRAMES} depth frames averaged",
        "calibration": {
            "positions": len(cal.names), "rms_mm": _r(cal.fit.rms_mm),
            "translation_vs_truth_mm": _r(np.linalg.norm(T[:3, 3] - cell.T_base_camera[:3, 3])),
            "rotation_vs_truth_deg": round(rotation_error_deg(T, cell.T_base_camera), 5),
        },
        "paper_mean_mm": PAPER_MEAN_MM,
        "target_mean_mm": TARGET_MEAN_MM,
        "seed": seed,
    }


def _r(x: float) -> float:
    return round(float(x), 4)


def format_table(res: dict) -> str:
    lines = [f"{'distance_mm':>11} {'corners':>8} {'mean_mm':>8} {'p95_mm':>8} {'max_mm':>8}"]
    for h in res["per_height"]:
        lines.append(f"{h['distance_mm']:11.0f} {h['corners']:8d} {h['mean_mm']:8.3f} {h['p95_mm']:8.3f} {h['max_mm']:8.3f}")
    lines.append(f"{'overall':>11} {res['corners']:8d} {res['overall_mean_mm']:8.3f} {res['overall_p95_mm']:8.3f} "
                 f"{res['overall_max_mm']:8.3f}")
    c = res["calibration"]
    lines.append(f"paper: mean {res['paper_mean_mm']} mm; target: mean <= {res['target_mean_mm']} mm")
    lines.append(f"calibration: {c['positions']} positions, RMS {c['rms_mm']:.3f} mm; against the truth "
                 f"{c['translation_vs_truth_mm']:.3f} mm, {c['rotation_vs_truth_deg']:.4f} deg")
    lines.append(f"noise model: {res['noise_model']}")
    return "\n".join(lines)


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", metavar="FILE", help="write the results as JSON")
    parser.add_argument("--seed", type=SEED, default=1)
    parser.add_argument("--positions", type=int_in(1, 1000), default=12, help="calibration positions (default 12)")
    parser.add_argument("--depth-offset-mm", type=finite(), default=DepthNoise.offset_mm,
                        help=f"systematic depth offset (default {DepthNoise.offset_mm:g})")
    parser.add_argument("--depth-scale", type=finite(), default=DepthNoise.scale,
                        help=f"systematic depth error per mm of distance (default {DepthNoise.scale:g})")
    parser.add_argument("--random-sigma-max-mm", type=finite(float, 0), default=DepthNoise.sigma_at_max_mm,
                        help="random depth sigma at the far end of the range (default: the published 17 mm)")


def run(args: argparse.Namespace) -> int:
    refusal = output_file_refusal(args.json, "--json")
    if refusal:
        print(f"edge accuracy: {refusal}", file=sys.stderr)
        return 2
    noise = DepthNoise(sigma_at_max_mm=args.random_sigma_max_mm, offset_mm=args.depth_offset_mm, scale=args.depth_scale)
    try:
        res = run_test(args.seed, args.positions, noise)
    except CalibrationError as exc:
        print(f"accuracy test: calibration refused: {exc.code}: {exc.message}", file=sys.stderr)
        return 3
    print(format_table(res))
    if args.json:
        try:
            write_json_atomic(args.json, res)
        except OSError as exc:  # e.g. the disk filled meanwhile
            print(f"edge accuracy: cannot write {args.json}: {exc.strerror or exc}", file=sys.stderr)
            return 2
        print(f"wrote {args.json}")
    return 0 if res["overall_mean_mm"] <= TARGET_MEAN_MM else 1
