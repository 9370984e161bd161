"""One synthetic RGB-D scene: a half-carcass on the cutting table under the Kinect.

Pipeline (all deterministic from the seed, with independent random streams
for the parameters, the shape, the props, the looks and the depth noise, so
``with_depth=False`` gives the same colour and masks as ``with_depth=True``):

1. ``draw_params`` and ``draw_anatomy``: what the scene is.
2. Layout: the camera pose above the table (base z up, table at z = 0); the
   carcass placed on the table in the image's axes (flips, rotation, offset).
3. A grid on the table holds heights (carcass, fixtures, clutter), classes
   and the shaded colour of every raised thing.
4. Every pixel's ray is cast against table + height field (``raycast``):
   the hit gives the class (truth masks), the colour and the true depth.
5. The table is textured and lit in image space; the camera adds its own
   effects; depth gets Kinect-like noise over ``n_frames`` and is averaged.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from edge.bundle import FrameBundle
from edge.camera.averaging import average_depth
from edge.synth import appearance as look
from edge.synth import carcass_look
from edge.synth.appearance import BODY, CLUTTER, FIXTURE, RIBS, SPINE
from edge.synth.camera import camera_pose, camera_unit, rays
from edge.synth.depth import NFOV_HALF_TAN, noisy_frames
from edge.synth.params import GENERATOR_VERSION, SceneParams, draw_params
from edge.synth.raycast import Grid, cast, ray_bundle, refine, sample
from edge.synth.shapes import Anatomy, draw_anatomy

VIEW_MARGIN_MM = 70.0  # carcass kept this far inside the visible table


def _unit(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


def _rot(deg: float) -> np.ndarray:
    a = np.deg2rad(deg)
    return np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])


class Layout:
    """Where things are: camera, image axes on the table, canonical -> plane coordinates."""

    def __init__(self, p: SceneParams, anatomy: Anatomy):
        w, h = p.size
        self.cam = camera_unit(w, h, p.camera_unit)
        self.T = camera_pose(p.camera_height_mm, p.camera_xy_mm, p.camera_tilt_deg, p.camera_yaw_deg)
        R, c = self.T[:3, :3], self.T[:3, 3]
        axis = R[:, 2]
        self.anchor = c[:2] + (-c[2] / axis[2]) * axis[:2]  # optical axis on the table
        self.e_u = _unit(R[:2, 0])
        self.e_v = _unit(R[:2, 1] - (R[:2, 1] @ self.e_u) * self.e_u)
        # canonical mm -> plane (mm along e_u, e_v from the anchor)
        M = _rot(p.rotation_deg) @ np.diag([-1.0 if p.flip_horizontal else 1.0, -1.0 if p.flip_vertical else 1.0])
        lo, hi = anatomy.body.min(axis=0), anatomy.body.max(axis=0)
        c0 = (lo + hi) / 2
        rel = (anatomy.body - c0) @ M.T
        half_u = c[2] / self.cam.fx * (w / 2) - VIEW_MARGIN_MM
        half_v = c[2] / self.cam.fy * (h / 2) - VIEW_MARGIN_MM
        if p.depth_fov_limited:  # keep the carcass where the narrow depth mode sees it
            half_u = min(half_u, c[2] * NFOV_HALF_TAN[0] * 0.8 - VIEW_MARGIN_MM)
            half_v = min(half_v, c[2] * NFOV_HALF_TAN[1] * 0.8 - VIEW_MARGIN_MM)
        off = []
        for k, half in enumerate((half_u, half_v)):
            a, b = -half - rel[:, k].min(), half - rel[:, k].max()
            mid, room = (a + b) / 2, max((b - a) / 2, 0.0)
            off.append(mid + p.offset_frac[k] * room)
        self.offset_mm = np.array(off)
        self.canon_to_plane = np.hstack([M, (self.offset_mm - M @ c0)[:, None]])

    def plane(self, canon_pts: np.ndarray) -> np.ndarray:
        return np.asarray(canon_pts) @ self.canon_to_plane[:, :2].T + self.canon_to_plane[:, 2]

    def table_xy(self, plane_pts: np.ndarray) -> np.ndarray:
        q = np.asarray(plane_pts, dtype=np.float64)
        return self.anchor + q[..., :1] * self.e_u + q[..., 1:2] * self.e_v


# ---------------------------------------------------------------- props


def _rect(center, size, angle_deg):
    w, h = size
    pts = np.array([(-w / 2, -h / 2), (w / 2, -h / 2), (w / 2, h / 2), (-w / 2, h / 2)])
    return pts @ _rot(angle_deg).T + center


def draw_props(rng: np.random.Generator, p: SceneParams, layout: Layout, anatomy: Anatomy):
    """Fixtures (clamps, bars) and clutter (fat, meat scraps, bone chips) in plane mm.

    Returns a list of (polygon, height_mm, material, kind). End clamps may
    reach over the shank or neck tip (a share of scenes), never over the
    spine or the ribs.
    """
    props = []
    L = anatomy.length_mm
    axis_dir = layout.canon_to_plane[:, 0] / np.linalg.norm(layout.canon_to_plane[:, 0])
    ang = np.rad2deg(np.arctan2(axis_dir[1], axis_dir[0]))
    body_pl = layout.plane(anatomy.body)
    ends = [(layout.plane(np.array([[0.0, anatomy.body[np.argmin(anatomy.body[:, 0]), 1]]]))[0], -1),
            (layout.plane(np.array([[L, anatomy.body[np.argmax(anatomy.body[:, 0]), 1]]]))[0], 1)]
    for i in range(p.n_fixtures):
        mat = str(rng.choice(["steel", "steel", "black", "plastic"]))
        height = rng.uniform(35.0, 110.0)
        size = (rng.uniform(40, 120), rng.uniform(50, 140))
        if i < 2:  # a clamp beyond one end of the carcass, along its axis
            tip, sgn = ends[i if rng.random() < 0.7 else 1 - i]
            gap = rng.uniform(-20.0, 60.0) if rng.random() < 0.25 else rng.uniform(8.0, 80.0)
            centre = tip + sgn * axis_dir * (gap + size[0] / 2) + rng.normal(0, 25, 2)
            props.append((_rect(centre, size, ang + rng.normal(0, 8)), height, mat, "fixture"))
        else:  # a bar or block somewhere beside the carcass
            k = int(rng.integers(0, len(body_pl)))
            out = body_pl[k] - body_pl.mean(axis=0)
            centre = body_pl[k] + _unit(out) * rng.uniform(60, 160)
            props.append((_rect(centre, (size[0] * rng.uniform(1, 3), size[1] * 0.5), rng.uniform(0, 180)),
                          height * 0.6, mat, "bar"))
    for _ in range(p.n_clutter):
        k = int(rng.integers(0, len(body_pl)))
        out = _unit(body_pl[k] - body_pl.mean(axis=0) + rng.normal(0, 30, 2))
        centre = body_pl[k] + out * rng.uniform(25, 220)
        r = rng.uniform(4, 22)
        a = np.linspace(0, 2 * np.pi, 12, endpoint=False)
        rr = r * rng.uniform(0.5, 1.3, len(a))
        poly = centre + np.column_stack([rr * np.cos(a), rr * np.sin(a) * rng.uniform(0.4, 1.0)]) @ _rot(rng.uniform(0, 180)).T
        mat = str(rng.choice(["fat", "fat", "meat", "bone", "sawdust"]))
        props.append((poly, rng.uniform(1.5, 9.0) if mat != "sawdust" else 0.8, mat, "clutter"))
    return props


# ---------------------------------------------------------------- the grid


def _fill(shape, polys_grid, value=1) -> np.ndarray:
    m = np.zeros(shape, np.uint8)
    cv2.fillPoly(m, [np.round(np.asarray(q) * 16).astype(np.int32) for q in polys_grid], value, cv2.LINE_8, 4)
    return m


def _thickness(u: np.ndarray, v: np.ndarray, L: float, r: dict) -> np.ndarray:
    """Smooth carcass thickness (mm) over canonical mm coordinates: thick leg, thin flap."""
    un, vn = u / L, v / L
    t = (r["base_mm"]
         + r["leg_mm"] * np.exp(-((un - 0.15) / 0.11) ** 2 - ((vn - 0.30) / 0.16) ** 2)
         + r["shoulder_mm"] * np.exp(-((un - 0.85) / 0.09) ** 2 - ((vn - 0.24) / 0.12) ** 2)
         - r["flap_thin_mm"] * np.clip((vn - 0.28) / 0.15, 0, 1) * np.clip((un - 0.42) / 0.08, 0, 1))
    return np.clip(t, 20.0, 80.0)


def build_grid(rng_look, p: SceneParams, layout: Layout, anatomy: Anatomy, props):
    """Heights, classes and shaded colour of everything raised, on a grid laid on the table."""
    c = layout.T[:3, 3]
    cell = 0.85 * c[2] / layout.cam.fx  # a little finer than one pixel on the table
    body_pl = layout.plane(anatomy.body)
    allpts = np.vstack([body_pl] + [q for q, *_ in props])
    margin = 40.0 + min(250.0, 110.0 * np.hypot(*p.light_offset_mm) / p.light_height_mm + 30.0)
    lo = allpts.min(axis=0) - margin
    hi = allpts.max(axis=0) + margin
    shape = (int(np.ceil((hi[1] - lo[1]) / cell)) + 1, int(np.ceil((hi[0] - lo[0]) / cell)) + 1)
    grid = Grid(origin_xy=layout.table_xy(lo), e_u=layout.e_u, e_v=layout.e_v, cell_mm=cell, shape=shape)
    to_g = lambda q: (np.asarray(q) - lo) / cell  # noqa: E731 - plane mm -> grid cells
    canon_to_grid = layout.canon_to_plane.copy()
    canon_to_grid[:, 2] -= lo
    canon_to_grid /= cell

    gpoly = lambda canon: to_g(layout.plane(canon))  # noqa: E731
    body = _fill(shape, [gpoly(anatomy.body)]).astype(bool)
    ribs = _fill(shape, [gpoly(anatomy.ribs)]).astype(bool) & body
    spine_full = _fill(shape, [gpoly(anatomy.spine)]).astype(bool) & body & ~ribs
    damage = np.zeros(shape, bool)
    if anatomy.damage:
        damage = _fill(shape, [gpoly(d.polygon) for d in anatomy.damage]).astype(bool) & spine_full
    spine = spine_full & ~damage
    cls = np.zeros(shape, np.uint8)
    cls[body] = BODY
    cls[ribs] = RIBS
    cls[spine] = SPINE

    albedo, spec, relief = carcass_look.paint_carcass(rng_look, p, cls, canon_to_grid, anatomy, cell, damage)

    # carcass heights: smooth thickness, rounded edges, small relief of bones
    height = np.zeros(shape, np.float32)
    ys, xs = np.nonzero(body)
    if len(xs):
        y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
        gy, gx = np.mgrid[y0:y1, x0:x1].astype(np.float64)
        A = canon_to_grid[:, :2]
        inv = np.linalg.inv(A)
        du, dv = gx - canon_to_grid[0, 2], gy - canon_to_grid[1, 2]
        u = inv[0, 0] * du + inv[0, 1] * dv
        v = inv[1, 0] * du + inv[1, 1] * dv
        t = _thickness(u, v, anatomy.length_mm, anatomy.relief)
        sub = body[y0:y1, x0:x1]
        soft_r = cv2.GaussianBlur(ribs[y0:y1, x0:x1].astype(np.float32), (0, 0), 12.0 / cell)
        soft_s = cv2.GaussianBlur(spine_full[y0:y1, x0:x1].astype(np.float32), (0, 0), 6.0 / cell)
        t = t - anatomy.relief["rib_dip_mm"] * soft_r + anatomy.relief["spine_rise_mm"] * soft_s
        d = cv2.distanceTransform(np.pad(sub, 1).astype(np.uint8), cv2.DIST_L2, 5)[1:-1, 1:-1]
        d = np.clip((d - 0.5) * cell / anatomy.relief["edge_radius_mm"], 0, 1)
        roll = np.sqrt(1 - (1 - d) ** 2)
        hh = (t + relief[y0:y1, x0:x1]) * roll
        height[y0:y1, x0:x1] = np.where(sub, np.maximum(hh, 0.05), 0).astype(np.float32)

    # props: fixtures may stand over the carcass ends; clutter stays on the table
    prop_id = np.zeros(shape, np.int32)
    materials = []
    keepout = cv2.dilate(body.astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * int(8 / cell) + 1,) * 2)).astype(bool)
    for q, h_mm, mat, kind in props:
        m = _fill(shape, [to_g(q)]).astype(bool)
        if kind == "clutter":
            m &= ~keepout & (cls == 0)
        elif kind == "bar" and (m & keepout).any():
            continue  # side bars stand beside the carcass, never on it
        if not m.any():
            continue
        d = cv2.distanceTransform(np.pad(m, 1).astype(np.uint8), cv2.DIST_L2, 3)[1:-1, 1:-1] * cell
        r = max(2.0, h_mm) if kind == "clutter" else 3.0
        hp = (h_mm * np.sqrt(1 - (1 - np.clip(d / r, 0, 1)) ** 2)).astype(np.float32)
        over = m & (hp >= height)
        if kind != "clutter":
            # a clamp over a carcass end: the clamp is seen, the carcass under it is not
            over = m
            keepout |= m
        height[over] = hp[over]
        cls[over] = CLUTTER if kind == "clutter" else FIXTURE
        materials.append(mat)
        prop_id[over] = len(materials)
    look.paint_props(rng_look, cls, prop_id, materials, albedo, spec, p, cell)
    return grid, cls, height, albedo, spec


def _lights(p: SceneParams, layout: Layout, rng) -> tuple[list[tuple[np.ndarray, float]], float]:
    key = np.array([*(layout.anchor + np.asarray(p.light_offset_mm)), p.light_height_mm])
    lights = [(key, p.light_gain)]
    if p.second_light:
        a = rng.uniform(0, 2 * np.pi)
        pos = np.array([*(layout.anchor + rng.uniform(300, 1200) * np.array([np.cos(a), np.sin(a)])),
                        rng.uniform(800, 2000)])
        lights.append((pos, p.light_gain * rng.uniform(0.2, 0.6)))
    # Normalise so the carcass centre receives about 1 (ambient included):
    # the exposure parameter, not the light placement, sets the brightness.
    centre = np.array([*layout.table_xy(layout.offset_mm), 40.0])
    cam = layout.T[:3, 3]
    total = p.ambient
    for pos, gain in lights:
        d = pos - centre
        ref = np.linalg.norm(pos - cam * np.array([1, 1, 0]))
        total += gain * (ref / np.linalg.norm(d)) ** 2 * max(d[2] / np.linalg.norm(d), 0.05)
    k = 1.0 / total
    return [(pos, gain * k) for pos, gain in lights], p.ambient * k


def _shadow(height: np.ndarray, grid: Grid, key: np.ndarray, centre_xy: np.ndarray) -> np.ndarray:
    """1 lit, 0 in the key light's shadow; one light direction for the whole grid, soft edges."""
    ldir = key - np.array([*centre_xy, 0.0])
    ldir /= np.linalg.norm(ldir)
    sx = (ldir[:2] @ grid.e_u) / ldir[2] / grid.cell_mm
    sy = (ldir[:2] @ grid.e_v) / ldir[2] / grid.cell_mm
    zmax = float(height.max())
    if zmax <= 0:
        return np.ones_like(height)
    n = int(np.clip(np.ceil(zmax * np.hypot(sx, sy) / 2.0), 4, 24))
    lit = np.ones_like(height)
    hh, ww = height.shape
    for k in range(1, n + 1):
        dz = zmax * k / n
        M = np.float32([[1, 0, sx * dz], [0, 1, sy * dz]])
        shifted = cv2.warpAffine(height, M, (ww, hh), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
        lit = np.minimum(lit, np.clip((height + dz - shifted) / 2.0 + 0.5, 0, 1))
    return cv2.GaussianBlur(lit, (0, 0), 2.0)


def shade_grid(p: SceneParams, layout: Layout, grid: Grid, cls, height, albedo, spec, lights, ambient):
    """Shaded colour of every raised cell (others 0, then padded outwards by a cell) and the shadow map."""
    hh, ww = height.shape
    centre = grid.to_table(np.array([ww / 2, hh / 2]))
    shadow = _shadow(height, grid, lights[0][0], centre)
    idx = np.flatnonzero(cls > 0)
    col = np.zeros((hh, ww, 3), np.float32)
    if idx.size == 0:
        return col, shadow
    dHr, dHc = np.gradient(height.astype(np.float32), np.float32(grid.cell_mm))
    gc, gr = dHc.ravel()[idx], dHr.ravel()[idx]
    eu, ev = grid.e_u.astype(np.float32), grid.e_v.astype(np.float32)
    n = np.column_stack([-gc * eu[0] - gr * ev[0], -gc * eu[1] - gr * ev[1], np.ones_like(gc)])
    n /= np.sqrt(np.einsum("ij,ij->i", n, n))[:, None]
    jj, ii = (idx % ww).astype(np.float32), (idx // ww).astype(np.float32)
    xy = grid.origin_xy.astype(np.float32)
    cm = np.float32(grid.cell_mm)
    pts = np.column_stack([xy[0] + cm * (jj * eu[0] + ii * ev[0]), xy[1] + cm * (jj * eu[1] + ii * ev[1]),
                           height.ravel()[idx]])
    shininess = 8.0 + 60.0 * p.wetness
    flat = look.shade(albedo.reshape(-1, 3)[idx], spec.ravel()[idx], n, pts, layout.T[:3, 3].astype(np.float32),
                      [(q.astype(np.float32), g) for q, g in lights], ambient, shininess, shadow.ravel()[idx])
    col.reshape(-1, 3)[idx] = flat
    # pad outwards so bilinear lookups at an object's rim do not blend with black
    grown = cv2.dilate(col, np.ones((3, 3), np.uint8))
    empty = cls == 0
    col[empty] = grown[empty]
    return col, shadow


def _table_light(p: SceneParams, layout: Layout, lights, spec_w: float) -> tuple[np.ndarray, np.ndarray]:
    """Diffuse factors (key, rest) and specular (key, rest) of the flat table, computed coarse."""
    rx, ry = rays(layout.cam)
    step = 8
    sx, sy = rx[::step, ::step].astype(np.float64), ry[::step, ::step].astype(np.float64)
    R, c = layout.T[:3, :3], layout.T[:3, 3]
    d = np.stack([R[i, 0] * sx + R[i, 1] * sy + R[i, 2] for i in range(3)], axis=-1)
    pts = c + (-c[2] / d[..., 2:3]) * d
    view = c - pts
    view /= np.linalg.norm(view, axis=-1, keepdims=True)
    shin = 20.0 if p.table == "stainless" else 6.0
    out = []
    for pos, gain in lights:
        l = pos - pts
        dist = np.linalg.norm(l, axis=-1, keepdims=True)
        l /= dist
        ref = np.linalg.norm(pos - c * np.array([1, 1, 0]))
        fall = (ref / dist[..., 0]) ** 2 * gain
        half = l + view
        half /= np.linalg.norm(half, axis=-1, keepdims=True)
        out.append((l[..., 2] * fall, spec_w * 0.6 * half[..., 2] ** shin * fall))
    diff_key, spec_key = out[0]
    diff_rest = sum(o[0] for o in out[1:]) if len(out) > 1 else np.zeros_like(diff_key)
    spec_rest = sum(o[1] for o in out[1:]) if len(out) > 1 else np.zeros_like(diff_key)
    w, h = p.size
    up = lambda a: cv2.resize(a.astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR)  # noqa: E731
    return np.stack([up(diff_key), up(diff_rest)]), np.stack([up(spec_key), up(spec_rest)])


def _image_rect(layout: Layout, grid: Grid, z_top: float) -> tuple[slice, slice]:
    from edge.geometry import invert_rigid, project, transform
    hh, ww = grid.shape
    corners = np.array([[0, 0], [ww, 0], [0, hh], [ww, hh]], dtype=np.float64)
    xy = grid.to_table(corners)
    pts = np.vstack([np.column_stack([xy, np.zeros(4)]), np.column_stack([xy, np.full(4, z_top)])])
    uv = project(transform(invert_rigid(layout.T), pts), layout.cam)
    w, h = layout.cam.width, layout.cam.height
    u0, v0 = np.floor(uv.min(axis=0)).astype(int) - 8
    u1, v1 = np.ceil(uv.max(axis=0)).astype(int) + 8
    return slice(max(v0, 0), min(v1, h)), slice(max(u0, 0), min(u1, w))


# ---------------------------------------------------------------- the scene


@dataclass(frozen=True, eq=False)
class SceneBuild:
    """Everything a scene is made of before it is imaged (for tests, calibration and the renderer)."""

    params: SceneParams
    anatomy: Anatomy
    layout: Layout
    props: list
    grid: Grid
    cls: np.ndarray  # grid classes (appearance.TABLE ... CLUTTER)
    height: np.ndarray  # grid heights above the table, mm (the true geometry, bilinear between cells)
    albedo: np.ndarray
    spec: np.ndarray
    r_look: np.random.Generator
    r_depth: np.random.Generator


def build_scene(seed: int, size: tuple[int, int] = (1280, 720), damaged_spine: bool | None = None) -> SceneBuild:
    """Draw and lay out one scene; deterministic by seed, one random stream per concern."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    w, h = int(size[0]), int(size[1])
    if w < 64 or h < 36:
        raise ValueError(f"size must be at least 64x36, got {w}x{h}")
    streams = [np.random.default_rng(s) for s in np.random.SeedSequence(int(seed)).spawn(5)]
    r_params, r_shape, r_props, r_look, r_depth = streams
    p = draw_params(r_params, (w, h), damaged_spine, int(seed))
    anatomy = _scaled(draw_anatomy(r_shape, p.breed, p.damaged_spine), p.scale)
    layout = Layout(p, anatomy)
    props = draw_props(r_props, p, layout, anatomy)
    grid, cls_g, height, albedo, spec = build_grid(r_look, p, layout, anatomy, props)
    return SceneBuild(p, anatomy, layout, props, grid, cls_g, height, albedo, spec, r_look, r_depth)


def generate_scene(seed: int, *, size: tuple[int, int] = (1280, 720), with_depth: bool = True,
                   raw_frames: bool = False, n_frames: int = 10, damaged_spine: bool | None = None) -> FrameBundle:
    """A synthetic frame bundle with truth masks (and noise-free depth), deterministic by seed.

    ``with_depth=False`` skips the depth (zeros, no ``depth_true``) and gives
    the same colour and masks. Sizes below the Kinect's 1280x720 are allowed
    here (training at low resolution) but cannot be written as bundles.
    """
    if n_frames < 1:
        raise ValueError(f"n_frames must be >= 1, got {n_frames}")
    sb = build_scene(seed, size, damaged_spine)
    p, anatomy, layout, props, grid = sb.params, sb.anatomy, sb.layout, sb.props, sb.grid
    cls_g, height, r_look, r_depth = sb.cls, sb.height, sb.r_look, sb.r_depth
    w, h = p.size
    lights, ambient = _lights(p, layout, r_look)
    col_g, shadow_g = shade_grid(p, layout, grid, cls_g, height, sb.albedo, sb.spec, lights, ambient)

    # table in image space
    px_per_mm = layout.cam.fx / p.camera_height_mm
    tex, tspec = look.table_texture(r_look, p, h, w, px_per_mm)
    look.draw_stains(r_look, p, tex, px_per_mm)
    diff, tsp = _table_light(p, layout, lights, tspec)

    z_top = float(height.max()) + 1.0
    rs, cs = _image_rect(layout, grid, z_top)
    rx, ry = rays(layout.cam)
    rb = ray_bundle(layout.T, rx[rs, cs], ry[rs, cs], grid)
    z_hit = cast(height, rb, z_top)
    gx, gy = rb.g0x + rb.gsx * z_hit, rb.g0y + rb.gsy * z_hit
    cls_rect = sample(cls_g, gx, gy, nearest=True)
    obj = cls_rect > 0
    shadow_rect = np.ones(cls_rect.shape, np.float32)
    shadow_rect[~obj] = sample(shadow_g, rb.g0x[~obj], rb.g0y[~obj], border=1.0)
    shadow = np.ones((h, w), np.float32)
    shadow[rs, cs] = shadow_rect
    # table: texture x (ambient + key light in/out of shadow + other light) + sheen,
    # with the camera's gains folded into the same pass
    illum = look.illuminant_bgr(p.colour_temperature_k, p.tint)
    gains = look.camera_gains(r_look, p, illum) * illum
    light = np.float32(ambient) + diff[0] * shadow + diff[1]
    img = tex * light[..., None]
    img += (tsp[0] * shadow + tsp[1])[..., None]
    img *= gains
    img_rect = img[rs, cs]
    img_rect[obj] = sample(col_g, gx[obj], gy[obj]) * gains
    color = look.camera_effects(r_look, p, img)

    cls_img = np.zeros((h, w), np.uint8)
    cls_img[rs, cs] = cls_rect
    truth = {
        "body": np.isin(cls_img, (BODY, RIBS, SPINE)),
        "ribs": cls_img == RIBS,
        "spine": cls_img == SPINE,
    }
    depth = np.zeros((h, w), np.uint16)
    raw: tuple[np.ndarray, ...] = ()
    if with_depth:
        R, c = layout.T[:3, :3], layout.T[:3, 3]
        dz = R[2, 0] * rx + R[2, 1] * ry + R[2, 2]
        depth_f = (-c[2] / dz).astype(np.float64)
        depth_f[rs, cs] = (refine(height, rb, z_hit) - rb.cz) / rb.dz
        truth["depth_true"] = np.clip(np.rint(depth_f), 0, 65535).astype(np.uint16)
        z_img = np.zeros((h, w), np.float32)
        z_img[rs, cs] = z_hit
        frames = noisy_frames(r_depth, p, depth_f, cls_img, z_img, color, n_frames, layout.cam)
        depth = average_depth(frames)
        if raw_frames:
            raw = tuple(frames)
    meta = {
        "source": "synthetic", "generator": GENERATOR_VERSION, **p.to_meta(),
        "anatomy": anatomy.facts, "offset_mm": [round(float(v), 2) for v in layout.offset_mm],
        "n_frames": n_frames if with_depth else 0, "with_depth": bool(with_depth),
        "props": [{"kind": k, "material": m, "height_mm": round(float(hh_), 1)} for _, hh_, m, k in props],
        "orientation": {"flip_vertical": p.flip_vertical, "flip_horizontal": p.flip_horizontal},
    }
    return FrameBundle(color_bgr=color, depth_mm=depth, camera=layout.cam, T_base_camera=layout.T,
                       meta=meta, raw_depth_mm=raw, truth=truth)


def _scaled(a: Anatomy, s: float) -> Anatomy:
    from dataclasses import replace
    facts = dict(a.facts, length_mm=round(a.length_mm * s, 1))
    return replace(a, length_mm=a.length_mm * s, body=a.body * s, spine=a.spine * s, ribs=a.ribs * s,
                   notch=a.notch * s, spine_axis=a.spine_axis * s, spine_thickness_mm=a.spine_thickness_mm * s,
                   rib_lines=[r * s for r in a.rib_lines],
                   damage=tuple(replace(d, polygon=d.polygon * s) for d in a.damage), facts=facts)
