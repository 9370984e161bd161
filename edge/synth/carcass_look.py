"""How the carcass looks, painted on the table grid: meat, fat, exposed ends, rib bones, the spine.

Every look is one randomised option among several (meat hue, fat cover,
rib contrast and edge bones, four spine looks, pale or dull bone): the model
trained on these scenes is checked on scenes from other generators, so the
anatomy, not one look, has to be what it learns.
"""

from __future__ import annotations

import cv2
import numpy as np

from edge.synth.appearance import BODY, RIBS, SPINE, fbm, jitter_colour
from edge.synth.params import SceneParams


def paint_carcass(rng: np.random.Generator, p: SceneParams, cls: np.ndarray, canon_to_grid: np.ndarray,
                  anatomy, cell_mm: float, damage_mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Albedo (H, W, 3), specular weight (H, W) and a small relief (mm) of the carcass cells.

    Painted on the carcass's bounding box only (the grid also holds the
    margins for props and shadows).
    """
    h, w = cls.shape
    albedo = np.zeros((h, w, 3), np.float32)
    spec = np.zeros((h, w), np.float32)
    relief = np.zeros((h, w), np.float32)
    ys, xs = np.nonzero((cls > 0) | damage_mask)
    if len(xs) == 0:
        return albedo, spec, relief
    y0, y1 = max(ys.min() - 2, 0), min(ys.max() + 3, h)
    x0, x1 = max(xs.min() - 2, 0), min(xs.max() + 3, w)
    c2g = canon_to_grid.copy()
    c2g[:, 2] -= (x0, y0)
    a, sp, r = _paint_crop(rng, p, cls[y0:y1, x0:x1], c2g, anatomy, cell_mm, damage_mask[y0:y1, x0:x1])
    albedo[y0:y1, x0:x1], spec[y0:y1, x0:x1], relief[y0:y1, x0:x1] = a, sp, r
    return albedo, spec, relief


def _bbox(mask: np.ndarray, pad: int) -> tuple[slice, slice] | None:
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        return None
    h, w = mask.shape
    return (slice(max(ys.min() - pad, 0), min(ys.max() + pad + 1, h)),
            slice(max(xs.min() - pad, 0), min(xs.max() + pad + 1, w)))


def _paint_crop(rng: np.random.Generator, p: SceneParams, cls: np.ndarray, canon_to_grid: np.ndarray,
                anatomy, cell_mm: float, damage_mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    h, w = cls.shape
    body = cls == BODY
    ribs = cls == RIBS
    spine = cls == SPINE
    carcass = body | ribs | spine | damage_mask
    mm = 1.0 / cell_mm  # cells per mm
    spec = np.zeros((h, w), np.float32)
    relief = np.zeros((h, w), np.float32)

    # meat: two tones in blotches, fine grain
    meat = np.asarray(p.meat_bgr, np.float32)
    meat_dark = meat * np.float32(rng.uniform(0.45, 0.8))
    n1 = fbm(rng, (h, w), 60 * mm)
    n2 = fbm(rng, (h, w), 14 * mm, octaves=2)
    t = np.clip(0.5 + 0.25 * n1, 0, 1)
    albedo = (meat + (meat_dark - meat) * t[..., None]) * (1.0 + 0.10 * n2)[..., None]

    # fat: a band on the outline, patches, marbling flecks and connective strokes in one blend
    dist = cv2.distanceTransform(np.pad(carcass, 1).astype(np.uint8), cv2.DIST_L2, 5)[1:-1, 1:-1] / mm
    band = rng.uniform(2.0, 18.0) * p.fat_cover
    fat = np.clip((band * (1 + 0.5 * fbm(rng, (h, w), 30 * mm)) - dist) / 4.0, 0, 1)
    fat = np.maximum(fat, 0.9 * np.clip((fbm(rng, (h, w), 45 * mm) - (2.3 - 1.0 * p.fat_cover)) * 1.5, 0, 1))
    fat = np.maximum(fat, 0.8 * np.clip((fbm(rng, (h, w), 5 * mm, octaves=2) - (2.6 - 1.2 * p.marbling)) * 2.0, 0, 1))
    sheet = np.zeros((h, w), np.float32)
    ys, xs = np.nonzero(body)
    for _ in range(int(rng.integers(0, 10)) if len(xs) else 0):
        k = int(rng.integers(0, len(xs)))
        pts = [(xs[k], ys[k])]
        ang = rng.uniform(0, 2 * np.pi)
        for _ in range(6):
            ang += rng.normal(0, 0.5)
            step = rng.uniform(10, 30) * mm
            pts.append((pts[-1][0] + step * np.cos(ang), pts[-1][1] + step * np.sin(ang)))
        cv2.polylines(sheet, [np.round(np.array(pts) * 16).astype(np.int32)], False, rng.uniform(0.3, 0.8),
                      max(1, int(rng.uniform(0.8, 2.5) * mm)), cv2.LINE_AA, 4)
    fat = np.maximum(fat, sheet * body)
    fat = np.maximum(fat, _fat_beside(rng, spine, body, mm))
    fat[spine] = 0
    fat_col = np.asarray(p.fat_bgr, np.float32)
    albedo += (fat_col - albedo) * fat[..., None]

    def to_grid(pts_mm):
        q = np.asarray(pts_mm, np.float64) @ canon_to_grid[:, :2].T + canon_to_grid[:, 2]
        return np.round(q * 16).astype(np.int32)

    _paint_ends(rng, carcass, albedo, spec, canon_to_grid, anatomy.length_mm, mm)

    box = _bbox(ribs, 4)
    if box is not None:
        _paint_ribs(rng, p, anatomy, ribs[box], albedo[box], spec[box], relief[box], fat_col, meat, mm,
                    lambda q: to_grid(q) - np.array([box[1].start, box[0].start]) * 16)
    box = _bbox(spine | damage_mask, 4)
    if box is not None:
        _paint_spine(rng, p, anatomy, spine[box], damage_mask[box], albedo[box], spec[box], relief[box], mm,
                     lambda q: to_grid(q) - np.array([box[1].start, box[0].start]) * 16)

    spec += carcass * np.float32(p.wetness) * (0.6 + 0.4 * np.clip(fbm(rng, (h, w), 8 * mm, 2), -1, 1))
    albedo *= carcass[..., None]
    return np.clip(albedo, 0, 1), np.clip(spec, 0, 1.5) * carcass, relief * carcass


def _fat_beside(rng, spine, body, mm) -> np.ndarray:
    """Sometimes pale fat patches against the spine band, on the body: pale next to the spine is not spine."""
    out = np.zeros(spine.shape, np.float32)
    if rng.random() >= 0.4 or not spine.any():
        return out
    ring = cv2.dilate(spine.astype(np.uint8), np.ones((3, 3), np.uint8), iterations=max(1, int(2 * mm))) > 0
    ys, xs = np.nonzero(ring & ~spine & body)
    for _ in range(int(rng.integers(1, 4)) if len(xs) else 0):
        k = int(rng.integers(len(xs)))
        axes = (max(1, int(rng.uniform(6, 25) * mm)), max(1, int(rng.uniform(4, 12) * mm)))
        cv2.ellipse(out, (int(xs[k]), int(ys[k])), axes, float(rng.uniform(0, 180)), 0, 360, float(rng.uniform(0.7, 1.0)), -1)
    return cv2.GaussianBlur(out, (0, 0), max(0.8, 1.5 * mm)) * body


# exposed ends: cut bone, skin or dried fat at the hock and the neck (pale, unlike the meat)
END_COLOURS = ((0.62, 0.74, 0.86), (0.78, 0.86, 0.92), (0.36, 0.46, 0.60), (0.55, 0.60, 0.78), (0.70, 0.78, 0.82))


def _paint_ends(rng, carcass, albedo, spec, canon_to_grid, length_mm, mm) -> None:
    """Sometimes a pale shank tip and a pale neck end (in place): the body class does not mean red."""
    want_shank, want_neck = rng.random() < 0.5, rng.random() < 0.3
    if not (want_shank or want_neck):
        return
    h, w = carcass.shape
    a, t = canon_to_grid[:, :2], canon_to_grid[:, 2]
    gy, gx = np.mgrid[0:h, 0:w].astype(np.float32)
    inv = np.linalg.inv(a)
    u = inv[0, 0] * (gx - t[0]) + inv[0, 1] * (gy - t[1])  # canonical mm along the carcass, 0 at the shank tip
    mottle = 0.8 + 0.2 * np.clip(fbm(rng, (h, w), 6 * mm, octaves=2), -2, 2)
    for wanted, reach, inside in ((want_shank, rng.uniform(0.03, 0.10), lambda f: f * length_mm - u),
                                  (want_neck, rng.uniform(0.02, 0.06), lambda f: u - (1 - f) * length_mm)):
        if not wanted:
            continue
        soft_mm = rng.uniform(1.5, 12.0)
        weight = np.clip(inside(reach) / soft_mm, 0, 1) * carcass * np.float32(rng.uniform(0.6, 1.0))
        col = jitter_colour(rng, END_COLOURS[int(rng.integers(len(END_COLOURS)))], 0.12)
        albedo += (col * mottle[..., None] - albedo) * weight[..., None]
        spec += weight * np.float32(rng.uniform(0.0, 0.3))


def _paint_ribs(rng, p, anatomy, ribs, albedo, spec, relief, fat_col, meat, mm, to_grid) -> None:
    """Pale rib bones between darker intercostal meat, sometimes under a membrane (in place).

    The region's posterior and anterior edges are bones themselves: the rib
    cage ends at its last and first ribs, and no rib tissue lies beyond them.
    The intercostal meat may look like any other meat, so the bones, not a
    tint, mark the region.
    """
    h, w = ribs.shape
    rng.random()  # drawn and unused: keeps every later draw of a seed where it was
    inter = meat * np.float32(rng.uniform(0.55, 0.95))
    tint = np.float32(rng.uniform(0.0, 0.6))
    albedo[ribs] = albedo[ribs] * (1 - tint) + inter * tint
    bone = np.zeros((h, w), np.uint8)
    n = len(anatomy.rib_lines)
    spacing = (anatomy.facts["ribs_mm"][1] - anatomy.facts["ribs_mm"][0]) / max(n, 1)
    # from thin bright lines (a trimmed rack) to wide bones under meat
    width_mm = spacing * rng.uniform(0.10, 0.55)
    width = max(1, int(round(width_mm * mm)))
    lines = list(anatomy.rib_lines) + _edge_ribs(anatomy.ribs, width_mm)
    for line in lines:
        cv2.polylines(bone, [to_grid(line)], False, 255, width, cv2.LINE_AA, 4)
    bone_f = (bone.astype(np.float32) / 255.0) * ribs
    prof = cv2.GaussianBlur(bone_f, (0, 0), max(width / 4, 0.6))
    bone_col = jitter_colour(rng, p.bone_bgr) * (0.75 + 0.25 * prof[..., None])
    albedo += (bone_col - albedo) * (bone_f * np.float32(p.rib_contrast))[..., None]
    relief += prof * np.float32(rng.uniform(0.5, 2.5)) * ribs
    spec += bone_f * 0.3
    membrane = ribs * np.clip(0.25 * fbm(rng, (h, w), 40 * mm), 0, 0.3)
    albedo += (fat_col - albedo) * membrane[..., None]


def _edge_ribs(polygon_mm: np.ndarray, width_mm: float) -> list[np.ndarray]:
    """The region's anterior (P2 -> P3) and posterior (ventral corner -> top) edges, inset by half a bone.

    Relies on how shapes.draw_anatomy builds the rib polygon: 40 points of
    the top edge, 11 of the anterior edge (the first rib), 11 of the ventral
    edge, 19 of the posterior edge (the last rib).
    """
    if len(polygon_mm) != 81:  # built some other way: no edge bones rather than bones in the wrong place
        return []
    inset = 0.5 * width_mm + 0.5
    anterior = polygon_mm[39:51] - (inset, 0.0)
    posterior = np.vstack([polygon_mm[61:], polygon_mm[:1]]) + (inset, 0.0)
    return [anterior, posterior]


SPINE_LOOKS = ("marrow", "blocks", "plain", "split")


def _paint_spine(rng, p, anatomy, spine, damage, albedo, spec, relief, mm, to_grid) -> None:
    """Vertebral bodies, discs and the spinal canal, in one of three looks; damage as blood (in place).

    ``marrow``: pink spongy bone (a saw cut through the bodies); ``blocks``:
    pale bone split into small blocks by disc and mid-line grooves, with a
    dark canal line (a cleaner cut, closer to the bone); ``plain``: a pale
    band with faint discs; ``split``: speckled vertebral bodies on one side
    of a wide dark-red canal line, paler or greyer processes on the other,
    both cut into blocks. A segmenter must not learn one of them.
    """
    h, w = spine.shape
    look = SPINE_LOOKS[int(rng.choice(4, p=(0.3, 0.25, 0.2, 0.25)))]
    bone_col = jitter_colour(rng, p.bone_bgr, 0.12)
    if rng.random() < 0.35:  # dull bone: greyer, browner, darker than the ribs' (a dried or scorched cut)
        dull = np.float32(rng.uniform(0.3, 0.8))
        brown = np.array([0.42, 0.50, 0.58], np.float32) * np.float32(rng.uniform(0.8, 1.2))
        bone_col = np.clip(bone_col * (1 - dull) + brown * dull, 0, 1).astype(np.float32)
    marrow = jitter_colour(rng, (0.35, 0.35, 0.75), 0.2)
    spongy_share = {"marrow": rng.uniform(0.2, 0.7), "blocks": rng.uniform(0.0, 0.25), "plain": rng.uniform(0.0, 0.15),
                    "split": rng.uniform(0.0, 0.15)}[look]
    spongy = np.clip(0.5 + 0.35 * fbm(rng, (h, w), 4 * mm, octaves=2), 0, 1) * np.float32(spongy_share)
    spine_col = bone_col + (marrow - bone_col) * spongy[..., None]
    axis, tau = anatomy.spine_axis, anatomy.spine_thickness_mm
    lines = np.zeros((h, w), np.uint8)
    s_axis = np.linspace(0, 1, len(axis))
    cuts = np.asarray(anatomy.vertebra_cuts, float)
    if look in ("blocks", "split") and len(cuts) > 1:  # two to five blocks per vertebra
        k = int(rng.integers(2, 6))
        cuts = np.interp(np.arange((len(cuts) - 1) * k + 1) / k, np.arange(len(cuts)), cuts)
    groove = 255 if look != "plain" else int(rng.integers(60, 140))
    for c in cuts:
        i = int(np.clip(np.searchsorted(s_axis, c), 1, len(axis) - 1))
        d = axis[i] - axis[i - 1]
        nrm = np.array([-d[1], d[0]]) / max(np.hypot(*d), 1e-9)
        nrm = nrm if nrm[1] > 0 else -nrm
        seg = np.array([axis[i] - nrm * 5, axis[i] + nrm * (tau[i] + 5)])
        cv2.polylines(lines, [to_grid(seg)], False, groove, max(1, int(rng.uniform(1.0, 3.0) * mm)), cv2.LINE_AA, 4)
    canal = _ventral(axis, tau * rng.uniform(0.2, 0.5))
    cv2.polylines(lines, [to_grid(canal)], False, 160, max(1, int(rng.uniform(2.0, 5.0) * mm)), cv2.LINE_AA, 4)
    disc_col = jitter_colour(rng, (0.30, 0.28, 0.62), 0.2)
    spine_col += (disc_col - spine_col) * (lines.astype(np.float32) / 255.0)[..., None]
    if look == "blocks":  # a mid-line groove and a dark canal line along the band
        mid = _ventral(axis, tau * rng.uniform(0.35, 0.65))
        dark = np.zeros((h, w), np.uint8)
        cv2.polylines(dark, [to_grid(mid)], False, 255, max(1, int(rng.uniform(1.5, 4.0) * mm)), cv2.LINE_AA, 4)
        canal_col = jitter_colour(rng, (0.10, 0.10, 0.45), 0.25)
        spine_col += (canal_col - spine_col) * (dark.astype(np.float32) / 255.0 * rng.uniform(0.6, 1.0))[..., None]
    if look == "split":
        _split_spine(rng, spine_col, axis, tau, bone_col, mm, to_grid, h, w)
    _stained_ends(rng.spawn(1)[0], p, spine_col, axis, tau, np.asarray(anatomy.vertebra_cuts, float), mm, to_grid, h, w)
    if rng.random() < 0.3:  # glossy pale bulges of bone inside the band
        blobs = np.clip((fbm(rng, (h, w), 6 * mm, octaves=2) - rng.uniform(0.6, 1.4)) * 2.0, 0, 1)
        white = jitter_colour(rng, (0.85, 0.90, 0.94), 0.06)
        spine_col += (white - spine_col) * blobs[..., None]
    sp = spine.astype(np.float32)
    albedo += (spine_col - albedo) * (sp * np.float32(rng.uniform(0.75, 1.0)))[..., None]
    relief += cv2.GaussianBlur(sp, (0, 0), 3 * mm) * np.float32(rng.uniform(1.0, 4.0) if look != "plain" else rng.uniform(0.3, 1.5))
    spec += sp * 0.4
    blood, dip = jitter_colour(rng, (0.08, 0.07, 0.35), 0.3), np.float32(rng.uniform(2.0, 6.0))
    if damage.any():  # torn meat and blood where bone is missing
        albedo[damage] = blood
        relief[damage] -= dip


def _stained_ends(rng, p, spine_col, axis, tau, cuts, mm, to_grid, h, w) -> None:
    """Sometimes a blood-stained last vertebra at either end of the band (in place).

    The column ends where the carcass was cut from the hind leg and from the
    neck: there the saw went across a vertebra, not along the column, so the
    end vertebra is cut spongy bone soaked with blood and smeared with meat,
    dark red rather than bone-coloured, while it is still spine. Over 0.5 to
    1.5 vertebrae from the end (the column's own disc spacing), at each end
    independently. Drawn from a stream of its own (``rng`` spawned by the
    caller), so every other draw of a seed is the one it was without it.
    """
    spacing = float(np.mean(np.diff(cuts))) if len(cuts) > 1 else 0.05
    s_axis = np.linspace(0, 1, len(axis))
    for end, share in ((0, 0.4), (1, 0.35)):  # posterior (the leg's cut), anterior (the neck's)
        if rng.random() >= share:
            continue
        reach = rng.uniform(0.5, 1.5) * spacing
        at = np.nonzero(s_axis <= reach if end == 0 else s_axis >= 1 - reach)[0]
        at = at if end == 0 else at[::-1]  # from the end inwards
        part, th = axis[at], tau[at] + 4.0
        if len(part) < 2:
            continue
        out = part[0] - part[1]
        out = out / max(np.hypot(*out), 1e-9) * (0.8 * float(th[0]) + 6.0)  # past the rounded cap
        line = np.vstack([part[0] + out, part])  # the band's dorsal edge from past its end inwards
        top, bot = _ventral(line, -4.0), _ventral(line, np.r_[th[0], th])
        mask = np.zeros((h, w), np.uint8)
        cv2.fillPoly(mask, [to_grid(np.vstack([top, bot[::-1]]))], 255, cv2.LINE_AA, 4)
        soft = cv2.GaussianBlur(mask.astype(np.float32) / 255.0, (0, 0), max(0.8, rng.uniform(2.0, 8.0) * mm))
        blood = jitter_colour(rng, (0.08, 0.07, 0.35), 0.3)
        stain = blood + (np.asarray(p.meat_bgr, np.float32) - blood) * np.float32(rng.uniform(0.0, 0.7))
        mottle = 0.85 + 0.15 * np.clip(fbm(rng, (h, w), 3 * mm, octaves=2), -2, 2)
        weight = soft * np.float32(rng.uniform(0.45, 0.9))
        spine_col += (stain * mottle[..., None] - spine_col) * weight[..., None]


def _ventral(line: np.ndarray, by_mm) -> np.ndarray:
    """The (N, 2) line in mm moved ventrally (+v) by ``by_mm``, one number or one per point."""
    return line + np.column_stack([np.zeros(len(line)), np.broadcast_to(by_mm, len(line))])


def _split_spine(rng, spine_col, axis, tau, bone_col, mm, to_grid, h, w) -> None:
    """The ``split`` look (in place): processes beyond a wide canal line, speckled bodies before it."""
    at = rng.uniform(0.3, 0.7)
    canal = _ventral(axis, tau * at)
    # the far side: a polygon from the canal line to past the band's other edge
    far = np.zeros((h, w), np.uint8)
    if rng.random() < 0.5:  # processes on the ventral side
        edge = _ventral(axis, tau + 8.0)
    else:
        edge = _ventral(axis, -8.0)
    cv2.fillPoly(far, [to_grid(np.vstack([canal, edge[::-1]]))], 255, cv2.LINE_AA, 4)
    grey = np.float32(rng.uniform(0.3, 0.8))
    proc_col = jitter_colour(rng, bone_col * (1 - grey) + grey * np.mean(bone_col) * rng.uniform(0.7, 1.0), 0.1)
    f = (far.astype(np.float32) / 255.0)[..., None]
    spine_col += (proc_col - spine_col) * f * np.float32(rng.uniform(0.5, 1.0))
    speck = np.clip(fbm(rng, (h, w), 1.5 * mm, octaves=1), -2, 2) * np.float32(rng.uniform(0.03, 0.12))
    spine_col *= (1.0 + speck * (1 - f[..., 0]))[..., None]
    line = np.zeros((h, w), np.uint8)
    cv2.polylines(line, [to_grid(canal)], False, 255, max(1, int(rng.uniform(2.0, 6.0) * mm)), cv2.LINE_AA, 4)
    red = jitter_colour(rng, (0.12, 0.10, 0.50), 0.25)
    spine_col += (red - spine_col) * (line.astype(np.float32) / 255.0 * rng.uniform(0.75, 1.0))[..., None]


