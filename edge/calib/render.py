"""Synthetic RGB-D captures of a checkerboard: ray casting plus a Kinect-like noise model.

Every pixel's ray (``edge.geometry.pixel_rays``, so the lens model is the
one the lifting code inverts) is intersected with the board plane and the
table plane behind it. Colour is anti-aliased by 3x3 supersampling over the
board; depth is the optical-axis distance at the pixel centre.

Noise model (``DepthNoise`` / ``ColourNoise``; ``describe()`` states it in words):

- depth, random, independent per frame: Gaussian, sigma growing linearly with
  distance up to the Azure Kinect's published bound (17 mm at the far end of
  the NFOV range, 3860 mm: 4.4 mm at 1 m), 1.5x on black squares (weak IR
  return), drawn per depth-sensor pixel (2x2 colour pixels after
  registration, so neighbouring colour pixels share noise), plus 0.3 %
  dropouts (0 = no measurement). Averaging frames removes this part.
- depth, systematic, the same in every frame (averaging keeps it): a
  constant offset plus a part proportional to distance, along the optical
  axis: z_meas = z * (1 + scale) + offset. A rigid calibration absorbs the
  part of it that looks like a rigid motion over the calibrated volume, not
  the rest (a depth offset is a radial stretch about the lens, not a shift).
- colour: 3x3 supersampled edges, Gaussian blur (lens + demosaicing),
  vignetting, shot + read noise, JPEG re-encoding (the Kinect's colour stream
  is MJPEG).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from edge.bundle import CameraIntrinsics
from edge.geometry import pixel_rays

from .marker import Checkerboard

NFOV_MAX_RANGE_MM = 3860.0  # Azure Kinect NFOV unbinned operating range end
KINECT_RANDOM_SIGMA_MAX_MM = 17.0  # published random error bound


@dataclass(frozen=True)
class DepthNoise:
    sigma_at_max_mm: float = KINECT_RANDOM_SIGMA_MAX_MM
    max_range_mm: float = NFOV_MAX_RANGE_MM
    dark_sigma_factor: float = 1.5
    sensor_block_px: int = 2
    dropout: float = 0.003
    # systematic: the published proportional bound in full, and a 2 mm constant
    # depth offset (see docs/CALIBRATION.md for why not the 11 mm worst case)
    offset_mm: float = 2.0
    scale: float = 0.001

    def sigma_mm(self, z_mm: np.ndarray | float) -> np.ndarray | float:
        return self.sigma_at_max_mm * np.asarray(z_mm) / self.max_range_mm

    def describe(self) -> str:
        return (
            f"depth random: Gaussian per frame, sigma = {self.sigma_at_max_mm:g} mm x z / {self.max_range_mm:g} mm "
            f"({self.sigma_mm(1000.0):.1f} mm at 1 m, {self.sigma_mm(1200.0):.1f} mm at 1.2 m), "
            f"x{self.dark_sigma_factor:g} on black squares, correlated over {self.sensor_block_px}x{self.sensor_block_px} "
            f"colour px (one depth-sensor pixel), {self.dropout * 100:g} % dropouts; "
            f"depth systematic (same every frame, not removed by averaging): z*(1+{self.scale:g}) + {self.offset_mm:g} mm "
            f"along the optical axis"
        )


@dataclass(frozen=True)
class ColourNoise:
    blur_sigma_px: float = 0.8
    read_sigma: float = 2.0
    shot_gain: float = 0.04  # variance in DN^2 per DN of signal
    vignetting: float = 0.25  # relative brightness loss at the image corners
    jpeg_quality: int = 90

    def describe(self) -> str:
        return (
            f"colour: 3x3 supersampled, Gaussian blur sigma {self.blur_sigma_px:g} px, vignetting {self.vignetting:g}, "
            f"noise sqrt({self.read_sigma:g}^2 + {self.shot_gain:g} I) DN, JPEG quality {self.jpeg_quality}"
        )


@dataclass(frozen=True)
class Capture:
    color_bgr: np.ndarray  # (H, W, 3) uint8
    depth_frames_mm: np.ndarray  # (F, H, W) uint16 raw frames
    depth_true_mm: np.ndarray  # (H, W) float64 noise-free optical-axis distance


WHITE, BLACK, TABLE = 0.85, 0.06, 0.35
_SUB = (-1.0 / 3.0, 0.0, 1.0 / 3.0)


@lru_cache(maxsize=4)
def _rays_and_steps(cam: CameraIntrinsics) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixel-centre rays and their change per pixel step (for sub-pixel samples)."""
    rays = pixel_rays(cam)
    return rays, np.gradient(rays, axis=1), np.gradient(rays, axis=0)


def _hit_plane(xy: np.ndarray, T_cam_plane: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rays (..., 2) against the plane z=0 of T_cam_plane -> depth, in-plane x, y (NaN where missed)."""
    R, t = T_cam_plane[:3, :3], T_cam_plane[:3, 3]
    n = R[:, 2]
    denom = xy[..., 0] * n[0] + xy[..., 1] * n[1] + n[2]
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (n @ t) / denom
    s = np.where(s > 0, s, np.nan)
    px = xy[..., 0] * s - t[0]
    py = xy[..., 1] * s - t[1]
    pz = s - t[2]
    bx = px * R[0, 0] + py * R[1, 0] + pz * R[2, 0]
    by = px * R[0, 1] + py * R[1, 1] + pz * R[2, 1]
    return s, bx, by


def board_albedo(bx: np.ndarray, by: np.ndarray, board: Checkerboard) -> tuple[np.ndarray, np.ndarray]:
    """Board-frame coordinates -> (albedo, on_board). Inner corners sit on integer square edges."""
    sq = board.square_mm
    half_w, half_h = (board.cols + 1) / 2 * sq, (board.rows + 1) / 2 * sq
    with np.errstate(invalid="ignore"):
        on = (np.abs(bx) <= half_w + board.margin_mm) & (np.abs(by) <= half_h + board.margin_mm)
        in_squares = (np.abs(bx) < half_w) & (np.abs(by) < half_h)
        i = np.floor(np.nan_to_num(bx) / sq + (board.cols + 1) / 2)
        j = np.floor(np.nan_to_num(by) / sq + (board.rows + 1) / 2)
    black = in_squares & ((i + j) % 2 == 0)
    return np.where(black, BLACK, WHITE), on


def _table_albedo(tx: np.ndarray, ty: np.ndarray) -> np.ndarray:
    # brushed-steel-like slow variation; fixed, so it is part of the scene, not noise
    return TABLE + 0.04 * np.sin(np.nan_to_num(tx) / 37.0) * np.cos(np.nan_to_num(ty) / 53.0)


def _scene(xy: np.ndarray, board: Checkerboard, T_cam_board: np.ndarray, T_cam_table: np.ndarray):
    """Nearest surface along each ray: (depth, albedo, on_board)."""
    zb, bx, by = _hit_plane(xy, T_cam_board)
    zt, tx, ty = _hit_plane(xy, T_cam_table)
    alb_b, on_b = board_albedo(bx, by, board)
    on_b &= np.isfinite(zb) & ~(zb > np.nan_to_num(zt, nan=np.inf))
    z = np.where(on_b, zb, zt)
    alb = np.where(on_b, alb_b, _table_albedo(tx, ty))
    return np.nan_to_num(z), alb, on_b


def render(cam: CameraIntrinsics, board: Checkerboard, T_cam_board: np.ndarray, T_cam_table: np.ndarray,
           rng: np.random.Generator, frames: int = 10,
           depth_noise: DepthNoise = DepthNoise(), colour_noise: ColourNoise = ColourNoise()) -> Capture:
    """One capture: colour image plus `frames` raw depth frames of the board over the table."""
    rays, du, dv = _rays_and_steps(cam)
    z, albedo, on_board = _scene(rays, board, T_cam_board, T_cam_table)

    # supersample only the board's bounding box: the table elsewhere is smooth
    vs, us = np.nonzero(on_board)
    coverage = albedo.copy()
    if vs.size:
        v0, v1 = max(vs.min() - 3, 0), min(vs.max() + 4, cam.height)
        u0, u1 = max(us.min() - 3, 0), min(us.max() + 4, cam.width)
        r, a, b = rays[v0:v1, u0:u1], du[v0:v1, u0:u1], dv[v0:v1, u0:u1]
        acc = np.zeros(r.shape[:2])
        for ou in _SUB:
            for ov in _SUB:
                acc += _scene(r + ou * a + ov * b, board, T_cam_board, T_cam_table)[1]
        coverage[v0:v1, u0:u1] = acc / len(_SUB) ** 2

    color = _colour(coverage, cam, rng, colour_noise)
    depth = np.stack([_depth_frame(z, albedo, rng, depth_noise) for _ in range(frames)])
    return Capture(color, depth, z)


def _colour(albedo: np.ndarray, cam: CameraIntrinsics, rng: np.random.Generator, cn: ColourNoise) -> np.ndarray:
    h, w = albedo.shape
    v, u = np.mgrid[0:h, 0:w]
    r2 = ((u - cam.cx) / (w / 2)) ** 2 + ((v - cam.cy) / (h / 2)) ** 2
    signal = 255.0 * albedo * (1.0 - cn.vignetting * r2 / 2.0)
    signal = cv2.GaussianBlur(signal, (0, 0), cn.blur_sigma_px)
    sigma = np.sqrt(cn.read_sigma ** 2 + cn.shot_gain * np.maximum(signal, 0.0))
    bgr = signal[..., None] + sigma[..., None] * rng.standard_normal((h, w, 3))
    img = np.clip(np.rint(bgr), 0, 255).astype(np.uint8)
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, cn.jpeg_quality])
    if not ok:
        raise RuntimeError("JPEG encoding failed")
    return cv2.imdecode(buf, cv2.IMREAD_COLOR)


def _depth_frame(z: np.ndarray, albedo: np.ndarray, rng: np.random.Generator, dn: DepthNoise) -> np.ndarray:
    h, w = z.shape
    k = dn.sensor_block_px
    n = rng.standard_normal((-(-h // k), -(-w // k))).repeat(k, 0).repeat(k, 1)[:h, :w]
    sigma = dn.sigma_mm(z) * np.where(albedo < 0.2, dn.dark_sigma_factor, 1.0)
    meas = z * (1.0 + dn.scale) + dn.offset_mm + sigma * n
    meas[(z <= 0) | (rng.random((h, w)) < dn.dropout)] = 0.0
    return np.clip(np.rint(meas), 0, 65535).astype(np.uint16)
