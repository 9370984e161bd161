"""A simulated cell for calibration: true camera pose, marker mount, robot positions, captures.

The truth lives only here; ``edge calibrate`` and ``edge accuracy`` see the
captures and the robot positions, as they would in the real cell.
Base frame: z up, the table top at z = 0; the camera looks down from ~1.25 m.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from edge.bundle import CameraIntrinsics, FrameBundle, write_bundle
from edge.camera.averaging import average_depth
from edge.geometry import invert_rigid, project, rigid_transform, rotation_xyz, transform

from .marker import Checkerboard
from .positions import write_positions
from .render import ColourNoise, DepthNoise, render

# The Azure Kinect colour camera at 1280x720 (a factory calibration's values)
KINECT_720P = CameraIntrinsics(
    1280, 720, 613.7699, 614.6151, 639.191, 357.2274,
    (0.076556, -0.057099, -0.000374, 0.000488, 0.011705, 0.02132, -0.009853, 0.003603),
)
CALIBRATION_BOARD = Checkerboard(cols=7, rows=5, square_mm=30.0, margin_mm=20.0)  # carried by the tool
TABLE_BOARD = Checkerboard(cols=9, rows=6, square_mm=40.0, margin_mm=25.0)  # the accuracy test's board


@dataclass(frozen=True)
class SimCell:
    camera: CameraIntrinsics
    T_base_camera: np.ndarray  # the truth the calibration should find
    marker_offset_mm: np.ndarray  # tool point -> marker grid centre, base frame
    R_base_marker: np.ndarray  # marker board orientation (fixed: the tool only translates)


def make_cell(rng: np.random.Generator, camera: CameraIntrinsics = KINECT_720P) -> SimCell:
    # looking straight down (x right, y down in the image) with a mounting error of a degree or two
    R_down = np.diag([1.0, -1.0, -1.0])
    tilt = rotation_xyz(*np.radians(rng.uniform(-1.5, 1.5, 2)), np.radians(rng.uniform(-4.0, 4.0)))
    t = np.array([rng.uniform(500, 700), rng.uniform(300, 450), rng.uniform(1230, 1270)])
    T = rigid_transform(tilt @ R_down, t)
    offset = np.array([rng.uniform(-40, 40), rng.uniform(-40, 40), rng.uniform(-140, -100)])
    # the board faces the camera, screwed to the tool with a small, unknown tilt and yaw
    R_marker = rotation_xyz(*np.radians(rng.uniform(-2.0, 2.0, 2)), np.radians(rng.uniform(-10, 10)))
    return SimCell(camera, T, offset, R_marker)


def board_visible(cell: SimCell, board: Checkerboard, T_base_board: np.ndarray, margin_px: float = 30.0) -> bool:
    """Whole board (with its margin) inside the image, at least margin_px from the edge."""
    hw = (board.cols + 1) / 2 * board.square_mm + board.margin_mm
    hh = (board.rows + 1) / 2 * board.square_mm + board.margin_mm
    outline = np.array([[-hw, -hh, 0], [hw, -hh, 0], [hw, hh, 0], [-hw, hh, 0]])
    cam_pts = transform(invert_rigid(cell.T_base_camera) @ T_base_board, outline)
    if np.any(cam_pts[:, 2] <= 0):
        return False
    px = project(cam_pts, cell.camera)
    w, h = cell.camera.width, cell.camera.height
    return bool(np.all((px[:, 0] > margin_px) & (px[:, 0] < w - margin_px) & (px[:, 1] > margin_px) & (px[:, 1] < h - margin_px)))


def point_at_depth(cell: SimCell, xy_base: np.ndarray, depth_mm: float) -> np.ndarray:
    """The base point above (x, y) whose camera depth (optical-axis distance) is depth_mm."""
    T_cb = invert_rigid(cell.T_base_camera)
    a = T_cb[2, :3]  # depth of a base point X = a . X + b
    b = T_cb[2, 3]
    z = (depth_mm - b - a[0] * xy_base[0] - a[1] * xy_base[1]) / a[2]
    return np.array([xy_base[0], xy_base[1], z])


def calibration_positions(cell: SimCell, n: int, rng: np.random.Generator, board: Checkerboard = CALIBRATION_BOARD,
                          depth_range_mm: tuple[float, float] = (950.0, 1200.0)) -> np.ndarray:
    """n robot positions putting the marker at spread-out places in view, on several depth layers."""
    layers = np.linspace(*depth_range_mm, max(2, min(4, n // 3)))
    cam_xy = cell.T_base_camera[:2, 3]
    out = []
    for i in range(n):
        depth = layers[i % len(layers)]
        for _ in range(200):
            xy = cam_xy + rng.uniform([-450, -250], [450, 250])
            centre = point_at_depth(cell, xy, depth)
            if board_visible(cell, board, rigid_transform(cell.R_base_marker, centre), margin_px=40.0):
                break
        else:
            raise RuntimeError("could not place the marker in view")
        out.append(centre - cell.marker_offset_mm)
    return np.array(out)


def T_base_marker(cell: SimCell, robot_mm: np.ndarray) -> np.ndarray:
    return rigid_transform(cell.R_base_marker, np.asarray(robot_mm, float) + cell.marker_offset_mm)


def capture(cell: SimCell, board: Checkerboard, T_base_board: np.ndarray, rng: np.random.Generator,
            frames: int = 10, depth_noise: DepthNoise = DepthNoise(), colour_noise: ColourNoise = ColourNoise(),
            meta: dict | None = None, keep_raw: bool = False) -> FrameBundle:
    """Render `frames` raw frames and average them as the camera does; a bundle with that depth."""
    T_cam_base = invert_rigid(cell.T_base_camera)
    cap = render(cell.camera, board, T_cam_base @ T_base_board, T_cam_base, rng, frames, depth_noise, colour_noise)
    depth = average_depth(cap.depth_frames_mm)
    return FrameBundle(
        color_bgr=cap.color_bgr, depth_mm=depth, camera=cell.camera,
        # the calibration is not known yet when its own captures are taken
        T_base_camera=np.eye(4),
        meta={"source": "synthetic", **(meta or {}), "frames_averaged": frames,
              "noise_model": depth_noise.describe() + "; " + colour_noise.describe()},
        raw_depth_mm=tuple(cap.depth_frames_mm) if keep_raw else (),
    )


def layout_positions(cell: SimCell, n: int, rng: np.random.Generator, layout: str = "spread",
                     board: Checkerboard = CALIBRATION_BOARD) -> np.ndarray:
    """Robot positions: 'spread' (several heights), 'plane' (one height) or 'line' (one row)."""
    if layout == "spread":
        return calibration_positions(cell, n, rng, board)
    if layout == "plane":
        return calibration_positions(cell, n, rng, board, depth_range_mm=(1100.0, 1100.0))
    if layout == "line":
        xs = np.linspace(-300.0, 300.0, n)
        centres = [point_at_depth(cell, cell.T_base_camera[:2, 3] + [x, 0.0], 1100.0) for x in xs]
        return np.array(centres) - cell.marker_offset_mm
    raise ValueError(f"unknown layout {layout!r}")


def write_synthetic_set(folder: Path, count: int, seed: int, board: Checkerboard = CALIBRATION_BOARD,
                        layout: str = "spread", depth_offset_mm: float | None = None, depth_scale: float | None = None,
                        frames: int = 10) -> np.ndarray:
    """Write `count` capture bundles and positions.json to `folder`; returns the true T_base_camera."""
    rng = np.random.default_rng(seed)
    cell = make_cell(rng)
    noise = DepthNoise(**{k: v for k, v in (("offset_mm", depth_offset_mm), ("scale", depth_scale)) if v is not None})
    robot = layout_positions(cell, count, rng, layout, board)
    folder.mkdir(parents=True)
    names = []
    for i, p in enumerate(robot):
        name = f"capture_{i:02d}"
        b = capture(cell, board, T_base_marker(cell, p), rng, frames, noise,
                    meta={"purpose": "handeye_calibration", "seed": seed, "robot_mm": p.tolist(),
                          "handeye": "identity placeholder: the calibration is what these captures are for"})
        write_bundle(b, folder / name)
        names.append(name)
    write_positions(folder / "positions.json", dict(zip(names, robot)), cell.marker_offset_mm)
    return cell.T_base_camera
