"""`edge calibrate`: fit T_base_camera from marker captures at known robot positions.

    edge calibrate CAPTURES [--positions FILE] [--marker-offset-mm X,Y,Z] [--out handeye.json]
    edge calibrate --synthetic DIR [--count N] [--seed S] [--layout spread|plane|line]

CAPTURES holds one frame bundle (BUNDLE.md) per robot position, one folder
each; the positions file (default CAPTURES/positions.json or .csv) pairs
them by folder name with the robot positions. ``--synthetic DIR`` first
writes such a set from the simulated cell, then calibrates it and compares
the result with the simulation's truth.

Exit status: 0 written, 3 calibration refused (the reason is printed),
2 bad command line, captures or positions file.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from edge.argtypes import SEED, finite, int_in
from edge.bundle import BundleError, FrameBundle, bundle_folders, read_bundle
from edge.files import output_file_refusal, write_json_atomic

from .handeye import CalibrationError, HandEyeFit, Limits, fit_handeye, rotation_error_deg
from .marker import Checkerboard, MarkerObservation, observe_marker
from .positions import load_positions

MAX_SYNTHETIC_POSITIONS = 1000  # a robot's calibration is a few dozen; a typo of 10^11 must not run for hours

EXIT_OK, EXIT_USAGE, EXIT_REFUSED = 0, 2, 3
_INPUT_CODES = {"positions_invalid", "capture_invalid", "marker_offset_missing"}


@dataclass(frozen=True)
class Calibration:
    fit: HandEyeFit
    names: list[str]
    robot_mm: np.ndarray
    marker_offset_mm: np.ndarray
    observations: list[MarkerObservation]


def calibrate_captures(captures: list[tuple[str, FrameBundle]], robot_mm: np.ndarray, marker_offset_mm,
                       board: Checkerboard, limits: Limits = Limits(), skip_missing: bool = False) -> Calibration:
    """Observe the marker in each capture and fit; raises CalibrationError with the reason."""
    robot_mm = np.asarray(robot_mm, float).reshape(-1, 3)
    if len(robot_mm) != len(captures):
        raise CalibrationError("positions_invalid", f"{len(captures)} captures but {len(robot_mm)} robot positions")
    names, obs, pos, missing = [], [], [], []
    for (name, bundle), p in zip(captures, robot_mm):
        try:
            o = observe_marker(bundle.color_bgr, bundle.depth_mm, bundle.camera, board, name=name)
        except CalibrationError as exc:
            if exc.code not in ("marker_not_found", "marker_depth_invalid"):
                raise
            missing.append(exc)
            continue
        names.append(name)
        obs.append(o)
        pos.append(p)
    if missing and not skip_missing:
        raise CalibrationError(missing[0].code, "; ".join(e.message for e in missing))
    if not obs:
        raise CalibrationError("too_few_positions", "no capture with a usable marker")
    offset = np.asarray(marker_offset_mm, float).reshape(3)
    fit = fit_handeye(np.array([o.centre_cam_mm for o in obs]), np.array(pos), offset, limits)
    return Calibration(fit, names, np.array(pos), offset, obs)


def handeye_json(cal: Calibration, board: Checkerboard) -> dict:
    f = cal.fit
    return {
        "T_base_camera": [[round(float(x), 9) for x in row] for row in f.T_base_camera],
        "method": "point registration of a tool-carried checkerboard (Kabsch, RANSAC), translation-only robot",
        "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "marker": {"cols": board.cols, "rows": board.rows, "square_mm": board.square_mm},
        "marker_offset_mm": [float(x) for x in cal.marker_offset_mm],
        "rms_mm": round(f.rms_mm, 4),
        "positions": len(cal.names),
        "inliers": int(f.inliers.sum()),
        "spread_mm": [round(s, 2) for s in f.spread_mm],
        "residuals": [
            {"capture": n, "robot_mm": [round(float(x), 3) for x in p], "residual_mm": round(float(r), 4), "inlier": bool(i),
             "board_fit_mm": round(o.board_fit_rms_mm, 4)}
            for n, p, r, i, o in zip(cal.names, cal.robot_mm, f.residuals_mm, f.inliers, cal.observations)
        ],
    }


def format_report(cal: Calibration) -> str:
    f = cal.fit
    lines = [f"{'capture':<16} {'robot x':>9} {'y':>9} {'z':>9} {'residual_mm':>12} {'inlier':>7} {'board_fit_mm':>13}"]
    for n, p, r, i, o in zip(cal.names, cal.robot_mm, f.residuals_mm, f.inliers, cal.observations):
        lines.append(f"{n:<16} {p[0]:9.2f} {p[1]:9.2f} {p[2]:9.2f} {r:12.3f} {'yes' if i else 'NO':>7} {o.board_fit_rms_mm:13.3f}")
    lines.append(f"RMS {f.rms_mm:.3f} mm, max {f.max_mm:.3f} mm over {int(f.inliers.sum())} of {len(cal.names)} positions "
                 f"(limit {f.limits.max_rms_mm:g} mm); position spread {f.spread_mm[0]:.0f} / {f.spread_mm[1]:.0f} / "
                 f"{f.spread_mm[2]:.0f} mm RMS")
    return "\n".join(lines)


def _vec3(text: str) -> np.ndarray:
    try:
        v = [float(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y,Z in mm, got {text!r}") from None
    if len(v) != 3 or not all(math.isfinite(x) for x in v):
        raise argparse.ArgumentTypeError(f"expected X,Y,Z in mm (three finite numbers), got {text!r}")
    return np.array(v)


def _board(text: str) -> Checkerboard:
    try:
        cols, rows, sq = text.lower().split("x")
        board = Checkerboard(int(cols), int(rows), float(sq))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected COLSxROWSxSQUARE_MM (inner corners), got {text!r}") from None
    if board.cols < 3 or board.rows < 3 or not (math.isfinite(board.square_mm) and board.square_mm > 0):
        raise argparse.ArgumentTypeError(f"a board has at least 3x3 inner corners and squares of a size > 0, "
                                         f"got {text!r}")
    return board


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("captures", nargs="?", help="folder of capture bundles, one sub-folder per robot position")
    parser.add_argument("--positions", help="positions file (.json or .csv); default CAPTURES/positions.json|.csv")
    parser.add_argument("--marker-offset-mm", type=_vec3, help="marker grid centre minus tool point, base frame, X,Y,Z "
                        "(overrides the positions file's marker_offset_mm; write --marker-offset-mm=-10,0,-120 "
                        "when it starts with a minus)")
    parser.add_argument("--board", type=_board, default=None, help="marker: COLSxROWSxSQUARE_MM inner corners (default 7x5x30)")
    parser.add_argument("--out", help="handeye.json to write (default CAPTURES/handeye.json)")
    parser.add_argument("--max-rms-mm", type=finite(float, 0), default=Limits.max_rms_mm)
    parser.add_argument("--inlier-mm", type=finite(float, 0), default=Limits.inlier_mm)
    parser.add_argument("--min-positions", type=finite(int, 0), default=Limits.min_positions)
    parser.add_argument("--min-spread-mm", type=finite(float, 0), default=Limits.min_spread_mm)
    parser.add_argument("--skip-missing", action="store_true", help="leave out captures without a usable marker "
                        "instead of refusing")
    g = parser.add_argument_group("simulation")
    g.add_argument("--synthetic", metavar="DIR", help="write simulated captures and positions to DIR (must not exist), then calibrate them")
    g.add_argument("--count", type=int_in(1, MAX_SYNTHETIC_POSITIONS), default=12,
                   help=f"simulated positions (default 12, at most {MAX_SYNTHETIC_POSITIONS})")
    g.add_argument("--seed", type=SEED, default=0)
    g.add_argument("--layout", choices=("spread", "plane", "line"), default="spread",
                   help="simulated positions: spread in 3D (default), all at one height, or on a line")
    g.add_argument("--depth-offset-mm", type=finite(), default=None, help="simulated systematic depth offset")
    g.add_argument("--depth-scale", type=finite(), default=None,
                   help="simulated systematic depth scale error (0.001 = 0.1 %%)")


def run(args: argparse.Namespace) -> int:
    board = args.board or Checkerboard()
    limits = Limits(args.min_positions, args.min_spread_mm, args.inlier_mm, args.max_rms_mm)
    truth = None
    if args.synthetic:
        if args.captures:
            print("edge calibrate: give either CAPTURES or --synthetic DIR", file=sys.stderr)
            return EXIT_USAGE
        if Path(args.synthetic).exists():
            print(f"edge calibrate: {args.synthetic} already exists (captures are never overwritten)", file=sys.stderr)
            return EXIT_USAGE
        from .synthetic import write_synthetic_set

        truth = write_synthetic_set(Path(args.synthetic), args.count, args.seed, board, args.layout,
                                    args.depth_offset_mm, args.depth_scale)
        args.captures = args.synthetic
        print(f"wrote {args.count} simulated captures to {args.synthetic}")
    if not args.captures:
        print("edge calibrate: CAPTURES folder (or --synthetic DIR) required", file=sys.stderr)
        return EXIT_USAGE
    root = Path(args.captures)
    refusal = output_file_refusal(Path(args.out) if args.out else root / "handeye.json", "--out")
    if refusal:  # before the fit: the report would be printed and nothing kept
        print(f"edge calibrate: {refusal}", file=sys.stderr)
        return EXIT_USAGE
    try:
        captures, robot_mm, offset = _load(root, args)
        cal = calibrate_captures(captures, robot_mm, offset, board, limits, args.skip_missing)
    except CalibrationError as exc:
        print(f"calibration refused: {exc.code}: {exc.message}", file=sys.stderr)
        return EXIT_USAGE if exc.code in _INPUT_CODES else EXIT_REFUSED
    print(format_report(cal))
    if truth is not None:
        T, T_true = cal.fit.T_base_camera, truth
        print(f"against the simulation's truth: translation {np.linalg.norm(T[:3, 3] - T_true[:3, 3]):.3f} mm, "
              f"rotation {rotation_error_deg(T, T_true):.4f} deg (the translation includes the simulated systematic "
              f"depth error, which the calibration absorbs)")
    out = Path(args.out) if args.out else root / "handeye.json"
    try:
        write_json_atomic(out, handeye_json(cal, board))
    except OSError as exc:  # a folder where the file should be, no permission, a full disk
        print(f"edge calibrate: cannot write {out}: {exc.strerror or exc}", file=sys.stderr)
        return EXIT_USAGE
    print(f"wrote {out}")
    return EXIT_OK


def _load(root: Path, args) -> tuple[list[tuple[str, FrameBundle]], np.ndarray, np.ndarray]:
    if not root.is_dir():
        raise CalibrationError("capture_invalid", f"{root}: not a folder of captures")
    pos_file = Path(args.positions) if args.positions else next(
        (root / n for n in ("positions.json", "positions.csv") if (root / n).is_file()), root / "positions.json")
    positions, file_offset = load_positions(pos_file)
    offset = args.marker_offset_mm if args.marker_offset_mm is not None else file_offset
    if offset is None:
        raise CalibrationError("marker_offset_missing", "the marker's offset from the tool point is needed "
                               "(--marker-offset-mm or marker_offset_mm in the positions file; see docs/CALIBRATION.md)")
    folders = [p.name for p in bundle_folders(root)]
    unmatched = sorted(set(folders) ^ set(positions))
    if unmatched:
        raise CalibrationError("positions_invalid", f"captures and positions do not match: {', '.join(unmatched)} "
                               "has no counterpart")
    captures = []
    for name in folders:
        try:
            captures.append((name, read_bundle(root / name, with_truth=False)))
        except BundleError as exc:
            raise CalibrationError("capture_invalid", f"{name}/{exc.file}: {exc.problem}") from None
    return captures, np.array([positions[n] for n in folders]), offset

