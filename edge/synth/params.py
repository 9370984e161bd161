"""Every parameter a synthetic scene draws, in one frozen record (goes to meta.json).

``draw_params(rng)`` draws the scene-level knobs (camera, pose of the carcass,
breed, lighting, table, camera effects, depth noise); the shape details and
texture noise are drawn later from their own streams. Ranges are wide on
purpose: the segmentation model trained on these scenes is judged on scenes
from generators nobody here has seen.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from edge.synth.shapes import BREEDS

GENERATOR_VERSION = "edge.synth 1.10"  # 1.1: three spine looks, thinner rib bones; 1.2: thinner spines, denser blocks;
# 1.3: a fourth spine look (split by a wide canal line), pale shank and neck ends, ribs closer to the spine;
# 1.4: dull (grey-brown) spine bone, pale bulges inside the band, fat patches against it;
# 1.5: the rib region's first and last bones on its edges (often), the intercostal tint optional then
# 1.6: the spine band flush with the dorsal edge (no back fat over it) in 40 % of carcasses
# 1.7: the spine band deeper towards its lumbar and/or cervical end (larger vertebral bodies there)
# 1.8: the rib region ends along its last and first rib bones (their slant and curve), not in a drawn bulge
# 1.9: sometimes a blood-stained last vertebra at either end of the spine band (the cuts from the leg and neck)
# 1.10: the rib region's first and last bones always on its edges (the rib cage ends at them)
DAMAGED_SHARE = 0.15
TABLES = ("stainless", "plastic", "white", "belt")


@dataclass(frozen=True)
class SceneParams:
    seed: int
    size: tuple[int, int]
    # camera
    camera_unit: int
    camera_height_mm: float
    camera_xy_mm: tuple[float, float]
    camera_tilt_deg: tuple[float, float]
    camera_yaw_deg: float
    # carcass
    breed: str
    scale: float  # individual size on top of the breed's length range
    flip_vertical: bool  # spine at the bottom of the image
    flip_horizontal: bool  # hind leg at the right
    rotation_deg: float  # in-plane, image sense (u right, v down)
    offset_frac: tuple[float, float]  # of the room left in view along image u, v
    damaged_spine: bool
    # carcass look
    meat_bgr: tuple[float, float, float]
    fat_bgr: tuple[float, float, float]
    bone_bgr: tuple[float, float, float]
    fat_cover: float  # 0..1, fat on the outline and in patches
    marbling: float  # 0..1, white flecks in the meat
    rib_contrast: float  # 0..1, how strongly rib bones stand out from the meat
    wetness: float  # 0..1, specular strength of the meat
    # table, fixtures, clutter
    table: str
    table_bgr: tuple[float, float, float]
    n_fixtures: int
    n_clutter: int
    n_stains: int
    # lighting (key light as a point light above the table, plus ambient)
    light_offset_mm: tuple[float, float]
    light_height_mm: float
    light_gain: float
    ambient: float
    colour_temperature_k: float
    tint: float
    second_light: bool
    # camera effects
    exposure: float
    gamma: float
    blur_sigma_px: float
    motion_blur_px: float
    noise_sigma: float  # sensor noise at mid grey, 0..1 scale
    jpeg_quality: int  # 0 = no compression
    vignetting: float
    # depth
    depth_sigma_1m_mm: float  # per-frame random error at 1 m, grows with distance squared
    depth_bias_mm: float  # systematic offset of every frame (the knob; 0 by default draw)
    flying_pixel_prob: float
    hole_rate: float  # scales invalid pixels in concave parts and corners
    multipath_mm: float  # extra distance measured in concave corners
    depth_fov_limited: bool  # NFOV depth does not cover the colour image's corners

    def to_meta(self) -> dict:
        d = asdict(self)
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in d.items()}


def _bgr(h_deg: float, s: float, v: float) -> tuple[float, float, float]:
    """Colour from hue (deg), saturation, value in 0..1, as linear-ish BGR 0..1."""
    h = (h_deg % 360) / 60.0
    c = v * s
    x = c * (1 - abs(h % 2 - 1))
    r, g, b = [(c, x, 0), (x, c, 0), (0, c, x), (0, x, c), (x, 0, c), (c, 0, x)][int(h) % 6]
    m = v - c
    return (round(b + m, 4), round(g + m, 4), round(r + m, 4))


def draw_params(rng: np.random.Generator, size: tuple[int, int] = (1280, 720),
                damaged_spine: bool | None = None, seed: int = -1) -> SceneParams:
    u = rng.uniform
    table = str(rng.choice(TABLES))
    table_bgr = {
        "stainless": _bgr(u(180, 230), u(0.0, 0.10), u(0.55, 0.85)),
        "plastic": _bgr(float(rng.choice([0, 40, 120, 200, 210, 50])), u(0.0, 0.45), u(0.6, 0.95)),
        "white": _bgr(u(0, 360), u(0.0, 0.06), u(0.75, 0.97)),
        "belt": _bgr(float(rng.choice([0, 200, 215, 120])), u(0.0, 0.5), u(0.55, 0.92)),
    }[table]
    damaged = bool(rng.random() < DAMAGED_SHARE) if damaged_spine is None else bool(damaged_spine)
    r = u(0.0, 900.0)
    a = u(0, 2 * np.pi)
    return SceneParams(
        seed=int(seed), size=(int(size[0]), int(size[1])),
        camera_unit=int(rng.integers(0, 6)),
        camera_height_mm=round(u(1000.0, 1200.0), 2),
        camera_xy_mm=(round(u(1250.0, 1850.0), 2), round(u(650.0, 1100.0), 2)),
        camera_tilt_deg=(round(u(-3.0, 3.0), 3), round(u(-3.0, 3.0), 3)),
        camera_yaw_deg=round(u(-4.0, 4.0), 3),
        breed=str(rng.choice(sorted(BREEDS))),
        scale=round(u(0.94, 1.06), 4),
        flip_vertical=bool(rng.random() < 0.5),
        flip_horizontal=bool(rng.random() < 0.5),
        rotation_deg=round(u(-20.0, 20.0), 3),
        offset_frac=(round(u(-1, 1), 4), round(u(-1, 1), 4)),
        damaged_spine=damaged,
        meat_bgr=_bgr(u(-12, 14), u(0.45, 0.85), u(0.35, 0.80)),
        fat_bgr=_bgr(u(25, 50), u(0.05, 0.35), u(0.75, 0.97)),
        bone_bgr=_bgr(u(10, 45), u(0.02, 0.30), u(0.70, 0.98)),
        fat_cover=round(u(0.0, 1.0), 3), marbling=round(u(0.0, 1.0), 3),
        rib_contrast=round(u(0.35, 1.0), 3), wetness=round(u(0.0, 1.0), 3),
        table=table, table_bgr=table_bgr,
        n_fixtures=int(rng.choice([0, 1, 2, 2, 3, 4])),
        n_clutter=int(rng.integers(0, 14)),
        n_stains=int(rng.integers(0, 10)),
        light_offset_mm=(round(r * np.cos(a), 1), round(r * np.sin(a), 1)),
        light_height_mm=round(u(700.0, 2200.0), 1),
        light_gain=round(u(0.6, 1.3), 3), ambient=round(u(0.15, 0.6), 3),
        colour_temperature_k=round(u(2800.0, 7500.0), 0), tint=round(u(-0.08, 0.08), 4),
        second_light=bool(rng.random() < 0.4),
        exposure=round(float(np.exp(u(-0.45, 0.35))), 4), gamma=round(u(0.8, 1.25), 3),
        blur_sigma_px=round(float(u(0.0, 1.6) * (rng.random() < 0.8)), 3),
        motion_blur_px=round(float(u(0.0, 4.0) * (rng.random() < 0.15)), 3),
        noise_sigma=round(u(0.004, 0.035), 4),
        jpeg_quality=int(rng.integers(60, 96)) if rng.random() < 0.5 else 0,
        vignetting=round(u(0.0, 0.35), 3),
        depth_sigma_1m_mm=round(u(0.8, 2.4), 3), depth_bias_mm=0.0,
        flying_pixel_prob=round(u(0.1, 0.6), 3), hole_rate=round(u(0.2, 1.0), 3),
        multipath_mm=round(u(1.0, 8.0), 2), depth_fov_limited=bool(rng.random() < 0.25),
    )
