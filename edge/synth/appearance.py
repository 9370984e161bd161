"""How a scene looks: fixture and clutter albedo on the table grid, the table
itself in image space, lighting, and the camera's own effects (the carcass's
own albedo is edge.synth.carcass_look).

Colours are float32 BGR in 0..1 (treated as linear light) until the camera
effects turn them into 8-bit. The looks are randomised widely (meat hue,
fat cover, rib contrast, wetness, table kind, light position and colour,
white balance, blur, noise, JPEG) because the model trained on these scenes
is checked on scenes from other generators: the anatomy, not one look, has
to be what it learns.
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np

from edge.synth.params import SceneParams

# classes in the grid and the image hit map
TABLE, BODY, RIBS, SPINE, FIXTURE, CLUTTER = 0, 1, 2, 3, 4, 5


def fbm(rng: np.random.Generator, shape: tuple[int, int], size_cells: float, octaves: int = 3,
        persistence: float = 0.55) -> np.ndarray:
    """Smooth random field of about unit spread: upsampled white noise, several octaves."""
    h, w = shape
    out = np.zeros(shape, np.float32)
    amp = 1.0
    for o in range(octaves):
        s = max(size_cells / 2 ** o, 1.5)
        small = rng.standard_normal((max(2, int(h / s) + 2), max(2, int(w / s) + 2))).astype(np.float32)
        out += amp * cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)
        amp *= persistence
    sd = float(out.std()) or 1.0
    return out / sd


def jitter_colour(rng, bgr, amount=0.08):
    return np.clip(np.asarray(bgr, np.float32) * rng.uniform(1 - amount, 1 + amount, 3), 0, 1).astype(np.float32)


def paint_props(rng: np.random.Generator, cls: np.ndarray, prop_id: np.ndarray, materials: list[str],
                albedo: np.ndarray, spec: np.ndarray, p: SceneParams, cell_mm: float) -> None:
    """Fixtures and clutter, in place. ``prop_id`` numbers the props (0 = none), ``materials`` by id - 1."""
    h, w = cls.shape
    mm = 1.0 / cell_mm
    grain = fbm(rng, (h, w), 3 * mm, octaves=2)
    for i, mat in enumerate(materials, start=1):
        m = prop_id == i
        if not m.any():
            continue
        if mat == "steel":
            col, s, g = jitter_colour(rng, (0.62, 0.62, 0.60), 0.2), 0.9, 0.06
        elif mat == "black":
            col, s, g = jitter_colour(rng, (0.08, 0.08, 0.09), 0.5), 0.3, 0.02
        elif mat == "plastic":
            col, s, g = jitter_colour(rng, [(0.8, 0.45, 0.1), (0.2, 0.8, 0.9), (0.9, 0.9, 0.9), (0.2, 0.6, 0.2)][
                int(rng.integers(0, 4))], 0.15), 0.4, 0.03
        elif mat == "fat":
            col, s, g = jitter_colour(rng, p.fat_bgr, 0.1), 0.5, 0.05
        elif mat == "meat":
            col, s, g = jitter_colour(rng, p.meat_bgr, 0.25), 0.6, 0.08
        elif mat == "bone":
            col, s, g = jitter_colour(rng, p.bone_bgr, 0.1), 0.3, 0.04
        else:  # sawdust
            col, s, g = jitter_colour(rng, (0.45, 0.62, 0.80), 0.2), 0.05, 0.1
        albedo[m] = np.clip(col * (1 + g * grain[m])[:, None], 0, 1)
        spec[m] = s
    # bolt holes on steel fixtures
    for i, mat in enumerate(materials, start=1):
        if mat != "steel":
            continue
        ys, xs = np.nonzero(prop_id == i)
        if len(xs) < 50:
            continue
        for _ in range(int(rng.integers(0, 5))):
            k = int(rng.integers(0, len(xs)))
            cv2.circle(albedo, (int(xs[k]), int(ys[k])), max(1, int(rng.uniform(2, 5) * mm)), (0.1, 0.1, 0.1), -1)


# ---------------------------------------------------------------- table (image space)


@lru_cache(maxsize=4)
def _noise_bank(h: int, w: int) -> np.ndarray:
    """A fixed tile of unit Gaussian noise, twice the image in each direction (fresh draws are slow)."""
    rng = np.random.default_rng(0x5EED)
    bank = rng.standard_normal((2 * h, 2 * w), dtype=np.float32)
    bank.setflags(write=False)
    return bank


def noise_tile(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    """A (h, w) window of unit Gaussian noise at a random offset of the bank (a view)."""
    bank = _noise_bank(h, w)
    oy, ox = int(rng.integers(0, h)), int(rng.integers(0, w))
    return bank[oy:oy + h, ox:ox + w]


def table_texture(rng: np.random.Generator, p: SceneParams, h: int, w: int, px_per_mm: float) -> tuple[np.ndarray, float]:
    """Table albedo (h, w, 3) in image space and its specular weight."""
    base = np.asarray(p.table_bgr, np.float32)
    low = fbm(rng, (h // 8 + 1, w // 8 + 1), 30, octaves=2)
    low = cv2.resize(low, (w, h), interpolation=cv2.INTER_LINEAR)
    fine = noise_tile(rng, h, w)
    if p.table == "stainless":
        if rng.random() < 0.75:
            streak = cv2.resize(rng.standard_normal((h, max(2, w // 90))).astype(np.float32), (w, h))
        else:
            streak = cv2.resize(rng.standard_normal((max(2, h // 90), w)).astype(np.float32), (w, h))
        shade = 1 + 0.05 * low + 0.06 * streak + 0.02 * fine
        spec = 0.9
    elif p.table == "plastic":
        shade = 1 + 0.03 * low + 0.015 * fine
        spec = 0.3
    elif p.table == "belt":
        pitch = rng.uniform(18, 45) * px_per_mm
        v, u = np.ogrid[:h, :w]
        ang = rng.uniform(-0.05, 0.05)
        a = (u * np.cos(ang) + v * np.sin(ang)) % pitch
        b = (v * np.cos(ang) - u * np.sin(ang)) % (pitch * rng.uniform(0.4, 1.0))
        line = np.minimum(np.minimum(a, pitch - a), 99) < 1.5 * px_per_mm
        line2 = np.minimum(b, 99) < 1.0 * px_per_mm
        shade = (1 + 0.03 * low + 0.02 * fine) * np.where(line | line2, 0.55, 1.0).astype(np.float32)
        spec = 0.2
    else:  # white
        shade = 1 + 0.06 * low + 0.02 * fine
        spec = 0.1
    tex = shade[..., None] * base
    if p.table in ("plastic", "white"):
        scratch = np.zeros((h, w), np.float32)
        for _ in range(int(rng.integers(0, 60))):
            x0, y0 = rng.uniform(0, w), rng.uniform(0, h)
            ang = rng.uniform(0, np.pi)
            ln = rng.uniform(10, 120) * px_per_mm
            cv2.line(scratch, (int(x0), int(y0)), (int(x0 + ln * np.cos(ang)), int(y0 + ln * np.sin(ang))),
                     rng.uniform(-0.12, 0.12), 1, cv2.LINE_AA)
        tex = tex * (1 + scratch)[..., None]
    return np.clip(tex, 0, 1).astype(np.float32), spec


def draw_stains(rng: np.random.Generator, p: SceneParams, tex: np.ndarray, px_per_mm: float) -> None:
    """Blood drops and smears, fat smears and water on the table, in place (image space)."""
    h, w = tex.shape[:2]
    for _ in range(p.n_stains):
        kind = rng.choice(["blood", "blood", "fat", "water"])
        col = {"blood": (0.06, 0.05, 0.30), "fat": p.fat_bgr, "water": tuple(np.asarray(p.table_bgr) * 0.8)}[str(kind)]
        cx, cy = rng.uniform(0, w), rng.uniform(0, h)
        r = rng.uniform(3, 40) * px_per_mm
        x0, y0 = int(max(cx - 3 * r, 0)), int(max(cy - 3 * r, 0))
        x1, y1 = int(min(cx + 3 * r, w)), int(min(cy + 3 * r, h))
        if x1 <= x0 or y1 <= y0:
            continue
        alpha = np.zeros((y1 - y0, x1 - x0), np.float32)
        for _ in range(int(rng.integers(1, 6))):
            c = (int(cx - x0 + rng.normal(0, r)), int(cy - y0 + rng.normal(0, r)))
            ax = (max(1, int(r * rng.uniform(0.2, 1.0))), max(1, int(r * rng.uniform(0.1, 0.6))))
            cv2.ellipse(alpha, c, ax, rng.uniform(0, 180), 0, 360, 1.0, -1, cv2.LINE_AA)
        alpha = cv2.GaussianBlur(alpha, (0, 0), max(r * 0.05, 0.5)) * rng.uniform(0.3, 0.9)
        roi = tex[y0:y1, x0:x1]
        roi += (np.asarray(col, np.float32) - roi) * alpha[..., None]


# ---------------------------------------------------------------- lighting


def illuminant_bgr(kelvin: float, tint: float) -> np.ndarray:
    """Rough colour of a light source (BGR gains, green = 1) from its temperature."""
    t = np.clip(kelvin, 1500, 12000) / 100.0
    r = 255.0 if t <= 66 else 329.7 * (t - 60) ** -0.1332
    g = 99.47 * np.log(t) - 161.12 if t <= 66 else 288.12 * (t - 60) ** -0.0755
    b = 255.0 if t >= 66 else (0.0 if t <= 19 else 138.52 * np.log(t - 10) - 305.04)
    rgb = np.clip(np.array([r, g, b]), 1, 255) / 255.0
    bgr = np.array([rgb[2], rgb[1], rgb[0]]) / rgb[1]
    bgr[1] *= 1 + tint
    return bgr.astype(np.float32)


def _normalised(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    norm = np.sqrt(np.einsum("ij,ij->i", v, v))
    return v / norm[:, None], norm


def shade(albedo: np.ndarray, spec_w: np.ndarray, normal: np.ndarray, points: np.ndarray,
          cam_xyz: np.ndarray, lights: list[tuple[np.ndarray, float]], ambient: float,
          shininess: float, shadow: np.ndarray | None) -> np.ndarray:
    """Lambert plus Blinn-Phong for point lights; points/normal (N, 3) in the base frame."""
    out = albedo * np.float32(ambient)
    view, _ = _normalised(cam_xyz - points)
    for k, (pos, gain) in enumerate(lights):
        ldir, dist = _normalised(pos - points)
        ref = float(np.linalg.norm(pos - cam_xyz * np.array([1, 1, 0], np.float32)))
        fall = (np.float32(ref) / dist) ** 2 * np.float32(gain)
        lam = np.clip(np.einsum("ij,ij->i", normal, ldir), 0, None)
        half, _ = _normalised(ldir + view)
        sp = np.clip(np.einsum("ij,ij->i", normal, half), 0, None) ** np.float32(shininess)
        f = fall * shadow if (shadow is not None and k == 0) else fall
        out += albedo * (lam * f)[:, None] + (spec_w * sp * f * np.float32(0.6))[:, None]
    return out.astype(np.float32)


# ---------------------------------------------------------------- camera effects


@lru_cache(maxsize=4)
def _radial2(h: int, w: int) -> np.ndarray:
    yy, xx = np.ogrid[:h, :w]
    r2 = (((xx - w / 2) / (w / 2)) ** 2 + ((yy - h / 2) / (w / 2)) ** 2).astype(np.float32)
    r2.setflags(write=False)
    return r2


def camera_gains(rng: np.random.Generator, p: SceneParams, illum: np.ndarray) -> np.ndarray:
    """Per-channel gain of light colour, the camera's imperfect white balance and exposure."""
    awb = rng.uniform(0.5, 1.0)  # how much of the light colour the camera corrects
    return (illum ** (1 - awb) * rng.uniform(0.96, 1.04, 3) * p.exposure).astype(np.float32)


def camera_effects(rng: np.random.Generator, p: SceneParams, img: np.ndarray) -> np.ndarray:
    """Vignetting, blur, sensor noise, tone curve and JPEG: float BGR (gains applied) -> uint8."""
    h, w = img.shape[:2]
    if p.vignetting > 0:
        img *= (1 - np.float32(p.vignetting) * _radial2(h, w))[..., None]
    # noise before blur would be smoothed away; real sensors add it after the optics
    if p.motion_blur_px > 0.5:
        k = int(np.ceil(p.motion_blur_px)) * 2 + 1
        ker = np.zeros((k, k), np.float32)
        ang = rng.uniform(0, np.pi)
        c = k // 2
        cv2.line(ker, (int(c - c * np.cos(ang)), int(c - c * np.sin(ang))),
                 (int(c + c * np.cos(ang)), int(c + c * np.sin(ang))), 1.0, 1)
        img = cv2.filter2D(img, -1, ker / ker.sum())
    if p.blur_sigma_px > 0.2:
        img = cv2.GaussianBlur(img, (0, 0), p.blur_sigma_px)
    # shot + read noise: sigma grows with the signal; one noise window per channel
    sig = np.float32(p.noise_sigma)
    for c in range(3):
        ch = img[..., c]
        ch += noise_tile(rng, h, w) * (sig * (0.5 + 0.5 * ch))
    out = cv2.convertScaleAbs(img, alpha=255.0)  # saturating, like the sensor
    if abs(p.gamma - 1.0) > 1e-3:
        lut = np.clip(255.0 * (np.arange(256) / 255.0) ** (1.0 / p.gamma) + 0.5, 0, 255).astype(np.uint8)
        out = cv2.LUT(out, lut)
    if p.jpeg_quality:
        ok, buf = cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, p.jpeg_quality])
        if ok:
            out = cv2.imdecode(buf, cv2.IMREAD_COLOR)
    return out
