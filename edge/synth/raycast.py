"""Rays of the colour camera against the table plane and a height field.

The scene's geometry is a height map on a regular grid laid on the table
(``Grid``): carcass, fixtures and clutter as heights above the table (base
z = 0), bilinear between cell centres. Each pixel's ray is marched down
through the height range and the first crossing refined by bisection, so the
masks, the colour and the noise-free depth all come from one hit point.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

MARCH_STEP_MM = 4.0
FAST_BISECT_STEPS = 6  # with cv2's bilinear (1/32-cell weights): to 0.06 mm
EXACT_BISECT_STEPS = 5  # then, for depth, on the exact bilinear geometry: 0.3 mm / 32 < 0.01 mm


@dataclass(frozen=True)
class Grid:
    """Cells on the table: cell (col j, row i) centre is origin + cell_mm*(j*e_u + i*e_v)."""

    origin_xy: np.ndarray  # (2,) base-frame table point of cell (0, 0)
    e_u: np.ndarray  # (2,) unit table direction of increasing column (image u, roughly)
    e_v: np.ndarray  # (2,) unit table direction of increasing row (image v, roughly)
    cell_mm: float
    shape: tuple[int, int]  # rows, cols

    def to_grid(self, xy: np.ndarray) -> np.ndarray:
        d = np.asarray(xy, dtype=np.float64) - self.origin_xy
        return np.stack([d @ self.e_u, d @ self.e_v], axis=-1) / self.cell_mm

    def to_table(self, g: np.ndarray) -> np.ndarray:
        g = np.asarray(g, dtype=np.float64)
        return self.origin_xy + self.cell_mm * (g[..., :1] * self.e_u + g[..., 1:2] * self.e_v)


def sample(img: np.ndarray, gx: np.ndarray, gy: np.ndarray, nearest: bool = False,
           border: float = 0.0) -> np.ndarray:
    """cv2.remap at arbitrary-shaped float coordinates (outside the grid: ``border``)."""
    shape = gx.shape
    n = gx.size
    if n == 0:
        return np.zeros(shape, dtype=img.dtype)
    cols = 1024
    rows = -(-n // cols)
    pad = rows * cols - n
    mx = np.pad(gx.ravel().astype(np.float32), (0, pad)).reshape(rows, cols)
    my = np.pad(gy.ravel().astype(np.float32), (0, pad)).reshape(rows, cols)
    out = cv2.remap(img, mx, my, cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_CONSTANT, borderValue=border)
    return out.reshape(rows * cols, *img.shape[2:])[:n].reshape(*shape, *img.shape[2:])


def bilinear(img: np.ndarray, gx: np.ndarray, gy: np.ndarray) -> np.ndarray:
    """Exact bilinear interpolation in float64 (the reference geometry; cv2 rounds to 1/32 cell)."""
    h, w = img.shape[:2]
    x = np.clip(np.asarray(gx, dtype=np.float64), 0, w - 1.000001)
    y = np.clip(np.asarray(gy, dtype=np.float64), 0, h - 1.000001)
    x0 = np.floor(x).astype(np.int64)
    y0 = np.floor(y).astype(np.int64)
    fx, fy = x - x0, y - y0
    a = img[y0, x0].astype(np.float64)
    b = img[y0, x0 + 1].astype(np.float64)
    c = img[y0 + 1, x0].astype(np.float64)
    d = img[y0 + 1, x0 + 1].astype(np.float64)
    out = (a * (1 - fx) + b * fx) * (1 - fy) + (c * (1 - fx) + d * fx) * fy
    inside = (np.asarray(gx) >= 0) & (np.asarray(gx) <= w - 1) & (np.asarray(gy) >= 0) & (np.asarray(gy) <= h - 1)
    return np.where(inside, out, 0.0)


@dataclass(frozen=True)
class RayBundle:
    """Per pixel of an image rectangle: where its ray meets the table and how it moves with height."""

    g0x: np.ndarray  # grid coords of the table-plane hit (z = 0), float64
    g0y: np.ndarray
    gsx: np.ndarray  # grid coords per mm of height along the ray
    gsy: np.ndarray
    dz: np.ndarray  # base-frame z of the ray direction (x, y, 1) rotated; depth = (z - cz) / dz
    cz: float


def ray_bundle(T_base_camera: np.ndarray, rx: np.ndarray, ry: np.ndarray, grid: Grid) -> RayBundle:
    R, c = T_base_camera[:3, :3], T_base_camera[:3, 3]
    x = rx.astype(np.float64)
    y = ry.astype(np.float64)
    dx = R[0, 0] * x + R[0, 1] * y + R[0, 2]
    dy = R[1, 0] * x + R[1, 1] * y + R[1, 2]
    dz = R[2, 0] * x + R[2, 1] * y + R[2, 2]
    sx, sy = dx / dz, dy / dz  # table displacement per mm of height
    px0 = c[0] - c[2] * sx
    py0 = c[1] - c[2] * sy
    ox, oy = px0 - grid.origin_xy[0], py0 - grid.origin_xy[1]
    eu, ev, k = grid.e_u, grid.e_v, 1.0 / grid.cell_mm
    return RayBundle(
        g0x=(ox * eu[0] + oy * eu[1]) * k, g0y=(ox * ev[0] + oy * ev[1]) * k,
        gsx=(sx * eu[0] + sy * eu[1]) * k, gsy=(sx * ev[0] + sy * ev[1]) * k,
        dz=dz, cz=float(c[2]),
    )


def cast(height: np.ndarray, rb: RayBundle, z_top: float) -> np.ndarray:
    """Height (mm above the table) where each ray first meets the height field; 0 = table.

    March down in MARCH_STEP_MM levels from the highest thing within the
    ray's reach, then bisect the first crossing (with cv2's bilinear, to
    about 0.1 mm): enough for where the ray lands (class and colour);
    ``refine`` brings it onto the exact geometry for depth.
    """
    shape = rb.g0x.shape
    z_hit = np.zeros(shape, dtype=np.float64)
    if z_top <= 0 or rb.g0x.size == 0:
        return z_hit
    reach = float(np.max(np.hypot(rb.gsx, rb.gsy))) * z_top + 2.0
    # The highest thing within a square of the ray's reach bounds where it can hit
    # (square: OpenCV dilates with rectangles in time independent of their size).
    k = 2 * int(np.ceil(reach)) + 1
    h32 = height.astype(np.float32, copy=False)
    hmax = cv2.dilate(h32, cv2.getStructuringElement(cv2.MORPH_RECT, (k, k)))
    start = sample(hmax, rb.g0x, rb.g0y)
    idx = np.flatnonzero(start > 0)
    if idx.size == 0:
        return z_hit
    g0x = rb.g0x.ravel()[idx].astype(np.float32)
    g0y = rb.g0y.ravel()[idx].astype(np.float32)
    gsx = rb.gsx.ravel()[idx].astype(np.float32)
    gsy = rb.gsy.ravel()[idx].astype(np.float32)
    z = np.minimum(start.ravel()[idx], z_top).astype(np.float32) + np.float32(0.01)
    n = idx.size
    lo = np.zeros(n, np.float32)  # first level at or below the surface
    hi = np.zeros(n, np.float32)  # the level above it
    todo = np.arange(n)
    step = np.float32(MARCH_STEP_MM)
    while todo.size:
        zt = z[todo]
        hz = sample(h32, g0x[todo] + gsx[todo] * zt, g0y[todo] + gsy[todo] * zt)
        got = (hz >= zt) | (zt <= 0)
        w = todo[got]
        lo[w] = np.maximum(zt[got], 0)
        hi[w] = np.maximum(zt[got], 0) + step
        todo = todo[~got]
        z[todo] -= step
    at_start = lo >= np.minimum(start.ravel()[idx], z_top)  # hit at the very first level: surface above start
    hi[at_start] = lo[at_start]
    # bisection on the exact geometry; a ray whose table point is bare table and
    # that crossed nothing on the way down is table
    ref = (hi > lo) & ((lo > 0) | (sample(h32, g0x, g0y) > 0))
    a, b = lo[ref], hi[ref]
    gx, gy, sx_, sy_ = g0x[ref], g0y[ref], gsx[ref], gsy[ref]
    for _ in range(FAST_BISECT_STEPS):
        m = np.float32(0.5) * (a + b)
        above = sample(h32, gx + sx_ * m, gy + sy_ * m) < m
        b = np.where(above, m, b)
        a = np.where(above, a, m)
    res = lo.astype(np.float64)
    res[ref] = 0.5 * (a + b)
    res[~ref & (lo <= 0)] = 0.0
    z_hit.ravel()[idx] = res
    return z_hit


def refine(height: np.ndarray, rb: RayBundle, z_hit: np.ndarray) -> np.ndarray:
    """``cast``'s heights brought onto the exact bilinear geometry (for the true depth)."""
    out = z_hit.copy()
    idx = np.flatnonzero(z_hit > 0)
    if idx.size == 0:
        return out
    z = z_hit.ravel()[idx]
    a, b = np.maximum(z - 0.15, 0.0), z + 0.15
    gx, gy = rb.g0x.ravel()[idx], rb.g0y.ravel()[idx]
    sx, sy = rb.gsx.ravel()[idx], rb.gsy.ravel()[idx]
    for _ in range(EXACT_BISECT_STEPS):
        m = 0.5 * (a + b)
        above = bilinear(height, gx + sx * m, gy + sy * m) < m
        b = np.where(above, m, b)
        a = np.where(above, a, m)
    out.ravel()[idx] = 0.5 * (a + b)
    return out
