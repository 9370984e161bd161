"""Domain randomisation on top of the generator's own, so the model does not fit one look.

Geometry (the paper's rotation and zoom, plus shift and mirror): one affine
warp from the cached view to the 512x288 network input, labels warped as
one-hot planes and arg-maxed. Photometry: brightness, contrast, gamma, white
balance, hue rotation, saturation, grey, channel shuffle, lighting gradients,
Gaussian and motion blur (the paper's blur), sensor noise, JPEG, clutter
blobs on the table (labelled background) and cut-outs on the carcass
(ignored in the loss). Every draw comes from the ``rng`` passed in, so a
sample is a pure function of (seed, index).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from training.data import CONTEXT

IGNORE = 255
OUT_SIZE = (512, 288)


def _affine(rng: np.random.Generator, src_size: tuple[int, int], zoom: tuple[float, float], shift_frac: float,
            max_rot_deg: float, base_scale: float) -> np.ndarray:
    """2x3 matrix mapping source pixels to output pixels."""
    sw, sh = src_size
    ow, oh = OUT_SIZE
    s = base_scale * math.exp(rng.uniform(math.log(zoom[0]), math.log(zoom[1])))
    a = math.radians(rng.uniform(-max_rot_deg, max_rot_deg))
    fx = -1.0 if rng.random() < 0.5 else 1.0
    fy = -1.0 if rng.random() < 0.5 else 1.0
    c, si = math.cos(a) * s, math.sin(a) * s
    lin = np.array([[c * fx, -si * fy], [si * fx, c * fy]])
    src_c = np.array([(sw - 1) / 2.0, (sh - 1) / 2.0])
    dst_c = np.array([(ow - 1) / 2.0, (oh - 1) / 2.0]) + rng.uniform(-shift_frac, shift_frac, 2) * np.array([ow, oh])
    t = dst_c - lin @ src_c
    return np.hstack([lin, t[:, None]])


def warp(img: np.ndarray, lab: np.ndarray, m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    # Shrinking by a large factor with a plain warp aliases: pre-blur in proportion.
    scale = math.sqrt(abs(np.linalg.det(m[:, :2])))
    if scale < 0.7:
        sigma = 0.5 / scale * 0.6
        img = cv2.GaussianBlur(img, (0, 0), sigma)
    out_img = cv2.warpAffine(img, m, OUT_SIZE, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    onehot = np.stack([(lab == k).astype(np.float32) for k in range(4)], axis=2)
    out_lab = cv2.warpAffine(onehot, m, OUT_SIZE, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return out_img, np.argmax(out_lab, axis=2).astype(np.uint8)


def geometric(rng: np.random.Generator, img: np.ndarray, lab: np.ndarray, view: str) -> tuple[np.ndarray, np.ndarray]:
    h, w = lab.shape
    if view == "crop":
        # The cached crop is CONTEXT x the runtime crop box: base scale maps the box onto 512 px.
        base = OUT_SIZE[0] / (w / CONTEXT)
        m = _affine(rng, (w, h), zoom=(0.8, 1.2), shift_frac=0.07, max_rot_deg=12.0, base_scale=base)
    else:
        m = _affine(rng, (w, h), zoom=(0.6, 1.6), shift_frac=0.2, max_rot_deg=25.0, base_scale=OUT_SIZE[0] / w)
    return warp(img, lab, m)


def _hue_shift(img: np.ndarray, deg: float, sat: float) -> np.ndarray:
    hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV_FULL).astype(np.float32)
    hsv[..., 0] = (hsv[..., 0] + deg * 256.0 / 360.0) % 256.0
    hsv[..., 1] = np.clip(hsv[..., 1] * sat, 0, 255)
    return cv2.cvtColor(hsv.astype(np.uint8), cv2.COLOR_HSV2BGR_FULL)


def _clutter(rng: np.random.Generator, img: np.ndarray, lab: np.ndarray) -> None:
    """Random blobs and bars on the table, never over the carcass; they stay background."""
    h, w = lab.shape
    free = lab == 0
    for _ in range(rng.integers(1, 5)):
        layer = np.zeros((h, w), np.uint8)
        cx, cy = rng.uniform(0, w), rng.uniform(0, h)
        r = rng.uniform(6, 45)
        n = int(rng.integers(3, 9))
        ang = np.sort(rng.uniform(0, 2 * np.pi, n))
        rad = r * rng.uniform(0.4, 1.0, n)
        pts = np.stack([cx + rad * np.cos(ang), cy + rad * np.sin(ang)], 1).astype(np.int32)
        cv2.fillPoly(layer, [pts], 1)
        sel = (layer == 1) & free
        colour = rng.integers(0, 256, 3)
        if rng.random() < 0.5:  # meat-like colours are the hard case
            colour = np.array([rng.integers(20, 120), rng.integers(20, 120), rng.integers(120, 255)])
        img[sel] = colour.astype(np.uint8)


def _cutout(rng: np.random.Generator, img: np.ndarray, lab: np.ndarray) -> None:
    h, w = lab.shape
    ys, xs = np.nonzero(lab)
    if len(xs) == 0:
        return
    k = int(rng.integers(len(xs)))
    cw, ch = int(rng.uniform(8, 40)), int(rng.uniform(8, 40))
    x0, y0 = max(0, xs[k] - cw // 2), max(0, ys[k] - ch // 2)
    img[y0 : y0 + ch, x0 : x0 + cw] = rng.integers(0, 256, 3).astype(np.uint8)
    lab[y0 : y0 + ch, x0 : x0 + cw] = IGNORE


def photometric(rng: np.random.Generator, img: np.ndarray, lab: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    img = img.copy()
    lab = lab.copy()
    if rng.random() < 0.3:
        _clutter(rng, img, lab)
    if rng.random() < 0.8:
        deg = rng.uniform(-180, 180) if rng.random() < 0.3 else rng.uniform(-20, 20)
        img = _hue_shift(img, deg, rng.uniform(0.5, 1.5))
    if rng.random() < 0.1:
        img = cv2.cvtColor(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), cv2.COLOR_GRAY2BGR)
    if rng.random() < 0.15:
        img = np.ascontiguousarray(img[..., rng.permutation(3)])
    f = img.astype(np.float32) / 255.0
    h, w = lab.shape
    if rng.random() < 0.5:  # lighting gradient / vignette
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        gx, gy = rng.uniform(-1, 1, 2)
        grad = 1.0 + rng.uniform(0.1, 0.5) * ((xx / w - 0.5) * gx + (yy / h - 0.5) * gy)
        f *= grad[..., None]
    f = f * rng.uniform(0.75, 1.25, 3)[None, None, :]  # white balance
    f = (f - 0.5) * rng.uniform(0.6, 1.4) + 0.5 + rng.uniform(-0.2, 0.2)  # contrast, brightness
    f = np.clip(f, 0, 1) ** rng.uniform(0.6, 1.6)  # gamma
    img = (f * 255.0 + 0.5).astype(np.uint8)
    r = rng.random()
    if r < 0.35:
        img = cv2.GaussianBlur(img, (0, 0), rng.uniform(0.3, 1.6))
    elif r < 0.45:
        k = int(rng.integers(3, 8))
        kern = np.zeros((k, k), np.float32)
        kern[k // 2, :] = 1.0 / k
        rot = cv2.getRotationMatrix2D(((k - 1) / 2, (k - 1) / 2), rng.uniform(0, 180), 1.0)
        kern = cv2.warpAffine(kern, rot, (k, k))
        img = cv2.filter2D(img, -1, kern / max(kern.sum(), 1e-6))
    if rng.random() < 0.5:
        noise = rng.normal(0, rng.uniform(1, 10), img.shape).astype(np.float32)
        img = np.clip(img.astype(np.float32) + noise, 0, 255).astype(np.uint8)
    if rng.random() < 0.2:
        ok, enc = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(rng.integers(30, 90))])
        img = cv2.imdecode(enc, cv2.IMREAD_COLOR)
    if rng.random() < 0.25:
        _cutout(rng, img, lab)
    return img, lab


def random_convolution(rng: np.random.Generator, img: np.ndarray) -> np.ndarray:
    """The image through a random 3->3 channel convolution, mixed with itself (RandConv, Xu et al. 2021).

    Colour and local contrast are scrambled while edges and texture stay where they are, so a
    network has to know a class by its structure rather than its colour. Kernels are 1-5 px, small
    enough not to move an edge by more than 2 px; each output channel keeps its input's mean and spread."""
    f = img.astype(np.float32)
    mean, std = f.reshape(-1, 3).mean(0), f.reshape(-1, 3).std(0) + 1e-3
    z = (f - mean) / std
    k = int(rng.choice((1, 3, 5)))
    w = rng.normal(0.0, 1.0 / math.sqrt(3 * k * k), (3, 3, k, k)).astype(np.float32)  # out, in, y, x
    out = np.zeros_like(z)
    for o in range(3):
        for i in range(3):
            out[..., o] += cv2.filter2D(z[..., i], -1, w[o, i], borderType=cv2.BORDER_REFLECT)
    o_mean, o_std = out.reshape(-1, 3).mean(0), out.reshape(-1, 3).std(0) + 1e-6
    conv = (out - o_mean) / o_std * std + mean
    alpha = rng.uniform(0.0, 1.0)
    return np.clip(alpha * f + (1 - alpha) * conv + 0.5, 0, 255).astype(np.uint8)


def shrink(img: np.ndarray, lab: np.ndarray, size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Area-downscale an input and its labels (ignored pixels stay ignored where they dominate)."""
    small = cv2.resize(img, size, interpolation=cv2.INTER_AREA)
    planes = np.stack([(lab == k).astype(np.float32) for k in (0, 1, 2, 3)], axis=2)
    soft = cv2.resize(planes, size, interpolation=cv2.INTER_AREA)  # OpenCV resizes at most 4 channels
    ignored = cv2.resize((lab == IGNORE).astype(np.float32), size, interpolation=cv2.INTER_AREA)
    idx = np.argmax(soft, axis=2).astype(np.uint8)
    return small, np.where(ignored > 0.5, IGNORE, idx).astype(np.uint8)


def sample(rng: np.random.Generator, img: np.ndarray, lab: np.ndarray, view: str, *, photo: bool = True) -> tuple[np.ndarray, np.ndarray]:
    img, lab = geometric(rng, img, lab, view)
    if photo:
        img, lab = photometric(rng, img, lab)
    return img, lab
