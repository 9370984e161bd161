"""The carcass from its height above the table (depth image + intrinsics; numpy + OpenCV only).

A half-carcass stands 30-125 mm above the cutting table at its thickest and
rolls down to the table at its outline. No colour, lighting or breed changes
that, so the registered depth gives a body mask that does not depend on how
the carcass looks:

1. **Table plane**: the depth back-projected on a sparse grid of the whole
   frame (``edge.geometry``, the bundle's intrinsics), a RANSAC plane (the
   table is most of the view), refined by least squares on its inliers; the
   depth noise on the table is measured from the same inliers (MAD).
2. **Height** of every crop pixel above that plane; ``body = height > T``,
   ``T`` a few noise sigmas (at least ``MIN_HEIGHT_MM``). Pixels without a
   measurement (0 in depth.png: holes, saturation, registration shadow) keep
   the network's verdict.
3. **Things that are not the carcass but stand on the table**: clutter and
   fixtures apart from the carcass are separate blobs that the network does
   not call carcass (only blobs the network mostly calls carcass are kept).
   A clamp pressed against or over a carcass end joins the carcass's blob:
   a clamp is a rigid block with a flat top parallel to the table, so a
   part that only the height finds (the network says table there) is dropped
   when its heights form such a plateau; a missed shank or neck tip slopes
   down to the table and is kept.

The caller (``infer.Segmenter``) fuses this with the network's classes: the
body is the height's, ribs and spine stay the network's inside it.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from edge.bundle import CameraIntrinsics
from edge.geometry import undistort_pixels

MIN_HEIGHT_MM = 2.0  # least height threshold, whatever the noise
NOISE_SIGMAS = 3.0  # height threshold in table-noise sigmas
RAY_STEP_PX = 8  # normalised rays are computed on this grid and interpolated (distortion is smooth)
FIT_POINTS = 12_000  # about this many depth samples for the plane fit
RANSAC_ITERATIONS = 96
RANSAC_INLIER_MM = 4.0
MIN_TABLE_SHARE = 0.3  # a plane that explains less of the frame is not the table: no depth fusion
MIN_BLOB_NET_SHARE = 0.5  # a height blob is the carcass when the network calls at least this share of it carcass
PLATEAU_MIN_MM = 20.0  # a flat part at least this high is a fixture's top ...
PLATEAU_SPREAD_MM = 5.0  # ... when this share of its pixels lie within this of its median height:
PLATEAU_SHARE = 0.8
MIN_PART_PX = 30  # smaller height-only parts are not judged (kept with the carcass)


@dataclass(frozen=True)
class TablePlane:
    """n . X = d in camera coordinates (mm), n unit and pointing at the camera; noise_mm: the table's sigma."""

    normal: tuple[float, float, float]
    d_mm: float
    noise_mm: float
    inlier_share: float

    @property
    def threshold_mm(self) -> float:
        return max(MIN_HEIGHT_MM, NOISE_SIGMAS * self.noise_mm)


_RAYS: dict[CameraIntrinsics, np.ndarray] = {}


def coarse_rays(cam: CameraIntrinsics) -> np.ndarray:
    """(x/z, y/z) at pixels (RAY_STEP_PX * i, RAY_STEP_PX * j), float32 (rows, cols, 2); cached per camera."""
    rays = _RAYS.get(cam)
    if rays is None:
        cols = np.arange(0, cam.width + RAY_STEP_PX, RAY_STEP_PX, dtype=np.float64)
        rows = np.arange(0, cam.height + RAY_STEP_PX, RAY_STEP_PX, dtype=np.float64)
        u, v = np.meshgrid(cols, rows)
        xy = undistort_pixels(np.column_stack([u.ravel(), v.ravel()]), cam)
        rays = xy.reshape(len(rows), len(cols), 2).astype(np.float32)
        if len(_RAYS) > 8:
            _RAYS.clear()
        _RAYS[cam] = rays
    return rays


def rays_on_grid(cam: CameraIntrinsics, x0: float, y0: float, step: float, size: tuple[int, int]) -> np.ndarray:
    """Normalised rays (h, w, 2) at pixels (x0 + step * i, y0 + step * j), interpolated from coarse_rays."""
    s = step / RAY_STEP_PX
    M = np.float32([[s, 0, x0 / RAY_STEP_PX], [0, s, y0 / RAY_STEP_PX]])
    flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
    return cv2.warpAffine(coarse_rays(cam), M, size, flags=flags, borderMode=cv2.BORDER_REPLICATE)


def fit_table(depth_mm: np.ndarray, cam: CameraIntrinsics, rng_seed: int = 0) -> TablePlane | None:
    """The table plane from the whole depth frame, or None when no plane explains enough of it."""
    H, W = depth_mm.shape
    k = max(1, int(round(np.sqrt(H * W / FIT_POINTS) / RAY_STEP_PX)))
    step = RAY_STEP_PX * k
    z = depth_mm[::step, ::step].astype(np.float32)
    rays = coarse_rays(cam)[::k, ::k][: z.shape[0], : z.shape[1]]
    ok = z > 0
    if ok.sum() < 100:
        return None
    zz = z[ok]
    P = np.column_stack([rays[..., 0][ok] * zz, rays[..., 1][ok] * zz, zz]).astype(np.float64)
    rng = np.random.default_rng(rng_seed)
    tri = P[rng.integers(0, len(P), (RANSAC_ITERATIONS, 3))]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(n, axis=1)
    good = norm > 1e-6
    if not good.any():
        return None
    n = n[good] / norm[good, None]
    d = np.einsum("ij,ij->i", n, tri[good, 0])
    counts = (np.abs(P @ n.T - d) < RANSAC_INLIER_MM).sum(axis=0)
    best = int(np.argmax(counts))
    nb, db = n[best], d[best]
    for thr in (RANSAC_INLIER_MM, None):
        r = P @ nb - db
        if thr is None:  # second pass: a band of a few measured sigmas
            mad = 1.4826 * np.median(np.abs(r[inl] - np.median(r[inl])))
            thr = max(1.0, 3.0 * mad)
        inl = np.abs(r) < thr
        c = P[inl].mean(axis=0)
        nb = np.linalg.svd(P[inl] - c, full_matrices=False)[2][2]
        db = float(nb @ c)
    if db > 0:  # orient the normal towards the camera (at the origin, above the table)
        nb, db = -nb, -db
    r = P @ nb - db
    inl = np.abs(r) < thr
    share = float(inl.mean())
    if share < MIN_TABLE_SHARE:
        return None
    noise = float(1.4826 * np.median(np.abs(r[inl] - np.median(r[inl]))))
    return TablePlane(tuple(float(v) for v in nb), db, noise, share)


def height_map(depth_mm: np.ndarray, cam: CameraIntrinsics, plane: TablePlane, x0: int, y0: int,
               size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """(height mm float32, valid bool) of the pixels [x0, x0 + w) x [y0, y0 + h) (may run past the frame)."""
    H, W = depth_mm.shape
    w, h = size
    z = np.zeros((h, w), np.float32)
    ix0, iy0, ix1, iy1 = max(0, x0), max(0, y0), min(W, x0 + w), min(H, y0 + h)
    if ix1 > ix0 and iy1 > iy0:
        z[iy0 - y0 : iy1 - y0, ix0 - x0 : ix1 - x0] = depth_mm[iy0:iy1, ix0:ix1]
    rays = rays_on_grid(cam, x0, y0, 1.0, size)
    n = np.float32(plane.normal)
    # signed distance to the plane, positive towards the camera: n . (z * (x, y, 1)) - d
    g = rays[..., 0] * n[0]
    g += rays[..., 1] * n[1]
    g += n[2]
    g *= z
    g -= np.float32(plane.d_mm)
    return g, z > 0


def body_from_height(height_mm: np.ndarray, valid: np.ndarray, net_body: np.ndarray,
                     threshold_mm: float) -> np.ndarray:
    """The carcass's body mask: pixels above the threshold in blobs the network calls carcass,
    fixture tops the network does not see as carcass removed, holes in the depth left to the network."""
    raw = np.where(valid, height_mm > threshold_mm, net_body)
    n, lab, stats, _ = cv2.connectedComponentsWithStats(raw.astype(np.uint8), connectivity=8)
    if n <= 1:
        return np.zeros_like(raw)
    on_net = np.bincount(lab[net_body], minlength=n)
    keep = on_net >= MIN_BLOB_NET_SHARE * stats[:, cv2.CC_STAT_AREA]
    keep[0] = False
    body = keep[lab]
    extra = body & ~net_body
    m, plab, pstats, _ = cv2.connectedComponentsWithStats(extra.astype(np.uint8), connectivity=8)
    for i in range(1, m):
        if pstats[i, cv2.CC_STAT_AREA] < MIN_PART_PX:
            continue
        x, y, w, h = pstats[i, :4]
        sel = plab[y : y + h, x : x + w] == i
        hs = height_mm[y : y + h, x : x + w][sel & valid[y : y + h, x : x + w]]
        if hs.size and _is_plateau(hs):
            body[y : y + h, x : x + w][sel] = False
    return body


def _is_plateau(heights: np.ndarray) -> bool:
    med = float(np.median(heights))
    return med >= PLATEAU_MIN_MM and float(np.mean(np.abs(heights - med) <= PLATEAU_SPREAD_MM)) >= PLATEAU_SHARE


def fuse(labels: np.ndarray, depth_mm: np.ndarray, cam: CameraIntrinsics, window: tuple[int, int, int, int],
         plane: TablePlane) -> np.ndarray:
    """The network's labels (uint8, whole frame) with the body from the height inside ``window``
    (x0, y0, x1, y1): added body pixels are carcass, ribs and spine stay only inside the body."""
    x0, y0, x1, y1 = window
    sub = labels[y0:y1, x0:x1]
    height, valid = height_map(depth_mm, cam, plane, x0, y0, (x1 - x0, y1 - y0))
    body = body_from_height(height, valid, sub != 0, plane.threshold_mm)
    out = labels.copy()
    fused = np.where(body, np.maximum(sub, 1), 0).astype(np.uint8)
    out[y0:y1, x0:x1] = fused
    return out
