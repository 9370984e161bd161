"""The half-carcass in the canonical anatomy of CUTTING.md, as polygons in mm.

Canonical frame: ``u`` along the carcass from the hind shank (u = 0, left) to
the neck (u = length, right), ``v`` downwards from the dorsal edge; the cut
face looks at the camera. Every shape is drawn so that every rule of the spec
is well defined and *stable*: each key point is a localised tip or corner, or
(the ribs' ends) a touch point on a flat stretch, which CUTTING v2 places in
the middle of the stretch, so a few pixels of mask noise move it by a few
pixels, not by centimetres.

- body: a smooth closed outline; hind leg lobe at the left, below the waist,
  with a clear notch on the ventral edge between 0.30 and 0.42 of the length
  (inside the spec's [L/4, L/2] window); the neck tapers at the right.
- spine: a band just inside the dorsal edge from the rump to the neck, with
  rounded ends (P4, P5) and one ventral bulge of a vertebral body (P6), often
  deeper towards one or both ends (lumbar and cervical vertebrae); in a
  share of carcasses (FLUSH_SPINE_SHARE) the back fat is trimmed and the split
  chine lies on the dorsal edge itself.
- ribs: below the spine with a small gap, bounded caudally and cranially by
  the last and first rib bones (so both ends follow the ribs' slant), P3 a
  ventral tip at the first rib's end; the Γ3 and Γ5 rays from P1 and P2 run
  up into the spine. Where the ribs stand square to the spine, P1 and P2 are
  touch points on a flat stretch, as on a real carcass.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# Lamb breeds: (half-carcass length mm, depth ratio, leg size) ranges. Lengths
# of a half lamb laid flat, shank to neck; the ranges overlap on purpose.
BREEDS: dict[str, tuple[tuple[float, float], tuple[float, float], tuple[float, float]]] = {
    "Merino": ((620.0, 760.0), (0.88, 1.00), (0.85, 1.00)),
    "Romney": ((680.0, 840.0), (0.95, 1.08), (0.95, 1.10)),
    "Perendale": ((650.0, 800.0), (0.92, 1.05), (0.90, 1.05)),
    "Coopworth": ((680.0, 830.0), (0.95, 1.08), (0.95, 1.10)),
    "Corriedale": ((700.0, 860.0), (0.95, 1.10), (0.95, 1.10)),
    "Texel": ((700.0, 880.0), (1.00, 1.15), (1.05, 1.25)),
    "Suffolk": ((740.0, 940.0), (1.00, 1.12), (1.00, 1.20)),
    "Poll Dorset": ((720.0, 900.0), (1.00, 1.14), (1.00, 1.20)),
}
# Share of carcasses whose spine band is flush with the dorsal edge (no back
# fat or meat over the split chine): the other generator's samples all look so.
FLUSH_SPINE_SHARE = 0.4


@dataclass(frozen=True)
class Damage:
    kind: str  # "gap" (full break), "crack" (partial), "hole", "chip"
    polygon: np.ndarray  # (N, 2) canonical mm: spine pixels removed here


@dataclass(frozen=True)
class Anatomy:
    """All in canonical mm (u right/anterior, v down/ventral)."""

    length_mm: float
    body: np.ndarray  # (N, 2) closed outline
    spine: np.ndarray  # (N, 2)
    ribs: np.ndarray  # (N, 2)
    notch: np.ndarray  # (2,) the designed P7
    spine_axis: np.ndarray  # (M, 2) top line of the spine, posterior -> anterior
    spine_thickness_mm: np.ndarray  # (M,) band thickness along spine_axis
    rib_lines: list[np.ndarray]  # rib bones, each (K, 2) dorsal -> ventral
    vertebra_cuts: np.ndarray  # (J,) positions along spine_axis (0..1) of discs
    damage: tuple[Damage, ...] = ()
    # thickness model, mm: base, leg, shoulder, rib dip, flap thinning, edge radius
    relief: dict[str, float] = field(default_factory=dict)
    facts: dict[str, object] = field(default_factory=dict)


def catmull_rom_closed(points: np.ndarray, per_segment: int = 24) -> np.ndarray:
    """Closed centripetal Catmull-Rom curve through points: smooth, no cusps."""
    p = np.asarray(points, dtype=np.float64)
    n = len(p)
    out = []
    t = np.linspace(0.0, 1.0, per_segment, endpoint=False)[:, None]
    for i in range(n):
        p0, p1, p2, p3 = p[(i - 1) % n], p[i], p[(i + 1) % n], p[(i + 2) % n]
        d01 = max(np.linalg.norm(p1 - p0) ** 0.5, 1e-6)
        d12 = max(np.linalg.norm(p2 - p1) ** 0.5, 1e-6)
        d23 = max(np.linalg.norm(p3 - p2) ** 0.5, 1e-6)
        m1 = (p2 - p1 + d12 * ((p1 - p0) / d01 - (p2 - p0) / (d01 + d12)))
        m2 = (p2 - p1 + d12 * ((p3 - p2) / d23 - (p3 - p1) / (d12 + d23)))
        t2, t3 = t * t, t * t * t
        seg = ((2 * t3 - 3 * t2 + 1) * p1 + (t3 - 2 * t2 + t) * m1
               + (-2 * t3 + 3 * t2) * p2 + (t3 - t2) * m2)
        out.append(seg)
    return np.vstack(out)


def _edge_at(outline: np.ndarray, u: float, ventral: bool) -> float:
    """v of the outline's ventral (largest v) or dorsal (smallest v) crossing at u."""
    a, b = outline, np.roll(outline, -1, axis=0)
    lo, hi = np.minimum(a[:, 0], b[:, 0]), np.maximum(a[:, 0], b[:, 0])
    sel = (lo <= u) & (hi > u)
    if not np.any(sel):
        raise ValueError(f"no outline crossing at u={u}")
    a, b = a[sel], b[sel]
    w = (u - a[:, 0]) / np.where(b[:, 0] != a[:, 0], b[:, 0] - a[:, 0], 1.0)
    v = a[:, 1] + w * (b[:, 1] - a[:, 1])
    return float(v.max() if ventral else v.min())


def _end_growth(rng: np.random.Generator, s: np.ndarray, tau0: float) -> np.ndarray:
    """Extra band thickness towards the spine's ends (units of L), at s = 0 (posterior) and 1 (anterior).

    The vertebral bodies are not one size along the column: the lumbar ones are
    longer and deeper than the thoracic, and the cervical ones at the neck larger
    again, so the sawn band deepens ventrally over its last 8-25 % at either end,
    both or neither. Drawn from a stream of its own (``rng`` spawned by the
    caller), so every other shape of a seed is the one it was without it.
    """
    extra = np.zeros_like(s)
    for at_end, share in ((s, 0.5), (1.0 - s, 0.4)):  # distance from the posterior / anterior end
        if rng.random() < share:
            reach = rng.uniform(0.08, 0.25)
            ramp = np.clip(1.0 - at_end / reach, 0.0, 1.0)
            extra += rng.uniform(0.3, 1.0) * tau0 * (0.5 - 0.5 * np.cos(np.pi * ramp))
    return extra


def draw_anatomy(rng: np.random.Generator, breed: str, damaged: bool) -> Anatomy:
    """One half-carcass of a breed, canonical mm. Shape parameters drawn from rng."""
    (len_lo, len_hi), (dep_lo, dep_hi), (leg_lo, leg_hi) = BREEDS[breed]
    L = float(rng.uniform(len_lo, len_hi))
    depth = float(rng.uniform(dep_lo, dep_hi))
    leg = float(rng.uniform(leg_lo, leg_hi))
    J = lambda s: float(rng.normal(0.0, s))  # noqa: E731 - small jitter in units of L

    # --- spine top line first; the dorsal outline is laid over it.
    us0 = rng.uniform(0.20, 0.29)
    us1 = rng.uniform(0.84, 0.90)
    vt0 = rng.uniform(0.060, 0.085) * depth
    vt1 = rng.uniform(0.065, 0.095) * depth
    bow = rng.uniform(-0.008, 0.006)  # <0 arched up
    tau0 = rng.uniform(0.026, 0.052)  # from a trimmed, thin chine to a thick one
    flush = bool(rng.random() < FLUSH_SPINE_SHARE)
    # fat and back meat above the spine; none (or a trace) on a trimmed back
    cover = rng.uniform(0.0, 0.004) if flush else rng.uniform(0.010, 0.022)

    def spine_top(u):
        s = (np.asarray(u) - us0) / (us1 - us0)
        return vt0 + (vt1 - vt0) * s + bow * 4 * s * (1 - s)

    # --- body control points (unit length), clockwise from the shank tip.
    ctrl = [
        (0.000, 0.26 + J(0.02)),  # shank tip (hock), the posterior end
        (0.035 + J(0.006), 0.17 + J(0.015)),
        (0.09 + J(0.01), 0.10 + J(0.01)),  # rump
        (0.16 + J(0.01), spine_top(0.16) - cover - 0.01),
    ]
    for u in np.linspace(us0 - 0.02, us1 + 0.01, 8):
        ctrl.append((u, float(spine_top(u)) - cover))
    # the neck tapers beyond the spine's end; a throat, then the brisket and
    # (in some carcasses) the stub of the fore shank below it
    neck_top = float(spine_top(us1)) + rng.uniform(0.035, 0.065) * depth
    neck_tip_v = neck_top + rng.uniform(0.04, 0.08) * depth
    neck_w = rng.uniform(0.06, 0.10) * depth
    ctrl += [
        (min(0.955, us1 + 0.065), neck_top),
        (1.000, neck_tip_v),  # neck tip, the anterior end
        (0.975 + J(0.004), neck_tip_v + neck_w),
        (0.925 + J(0.008), neck_tip_v + neck_w + rng.uniform(0.03, 0.06) * depth),  # throat
    ]
    if rng.random() < 0.5:
        shank = rng.uniform(0.03, 0.07) * depth
        ctrl += [(0.885, rng.uniform(0.40, 0.44) * depth), (0.87 + J(0.01), 0.44 * depth + shank),
                 (0.83, rng.uniform(0.44, 0.48) * depth)]
    else:
        ctrl += [(0.87 + J(0.01), rng.uniform(0.39, 0.44) * depth)]  # brisket
    ctrl += [
        (0.76 + J(0.01), rng.uniform(0.44, 0.49) * depth),
        (0.64 + J(0.01), rng.uniform(0.45, 0.50) * depth),  # belly flap
        (0.53 + J(0.008), rng.uniform(0.40, 0.45) * depth),  # flank
    ]
    notch_u = rng.uniform(0.33, 0.39)
    notch_v = rng.uniform(0.29, 0.33) * depth
    ctrl += [
        (notch_u + 0.05, notch_v + rng.uniform(0.02, 0.04) * depth),
        (notch_u, notch_v),  # the hind-leg notch (designed P7)
        (notch_u - 0.035, notch_v + 0.07 * leg),  # front of the hind leg (stifle)
        (notch_u - 0.10, (0.44 + rng.uniform(0.0, 0.05)) * depth * leg),
        (0.15 + J(0.01), (0.47 + rng.uniform(0.0, 0.04)) * depth * leg),
        (0.06 + J(0.008), (0.42 + rng.uniform(0.0, 0.04)) * depth * leg),
        (0.018, 0.33 + J(0.015)),
    ]
    body = catmull_rom_closed(np.array(ctrl), per_segment=20)
    # Ragged fat edge: a low-amplitude wobble along the outline normal.
    n = len(body)
    k = np.arange(n) / n * 2 * np.pi
    wob = sum(rng.uniform(0.0, 0.0025) * np.sin(f * k + rng.uniform(0, 2 * np.pi)) for f in (7, 13, 23))
    tang = np.roll(body, -1, axis=0) - np.roll(body, 1, axis=0)
    normal = np.column_stack([tang[:, 1], -tang[:, 0]])
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-9)
    body = body + normal * wob[:, None]

    # --- spine band: top line, thickness with one vertebral bulge (P6).
    m = 120
    su = np.linspace(us0, us1, m)
    stop = spine_top(su)
    s = np.linspace(0.0, 1.0, m)
    sb = rng.uniform(0.10, 0.90)
    bump = rng.uniform(0.35, 0.70) * tau0
    wb = rng.uniform(0.04, 0.09) / (us1 - us0)
    tau = tau0 * (1 + 0.08 * np.sin(2 * np.pi * (s * rng.uniform(0.6, 1.4) + rng.uniform(0, 1))))
    tau = tau + bump * np.exp(-0.5 * ((s - sb) / wb) ** 2) + _end_growth(rng.spawn(1)[0], s, tau0)
    top = np.column_stack([su, stop])
    bot = np.column_stack([su, stop + tau])[::-1]
    r0, r1 = tau[0] / 2, tau[-1] / 2
    a = np.linspace(np.pi / 2, 3 * np.pi / 2, 16)[1:-1]
    cap0 = np.column_stack([us0 + r0 * np.cos(a) * 1.2, stop[0] + r0 + r0 * np.sin(a)])  # bottom -> top
    a1 = np.linspace(-np.pi / 2, np.pi / 2, 16)[1:-1]
    cap1 = np.column_stack([us1 + r1 * np.cos(a1) * 1.2, stop[-1] + r1 + r1 * np.sin(a1)])
    spine = np.vstack([top, cap1, bot, cap0])

    def spine_bottom(u):
        return np.interp(u, su, stop + tau)

    # --- ribs below the spine: the inner face of the rib cage. It ends where the last rib (caudally) and the
    # first rib (cranially) are, and the ribs are near-parallel bones, so both ends run along the ribs' own
    # slant and curve: straight-ish edges, not bulges. Dorsally a small gap below the vertebral bodies (the rib
    # heads lie under the hypaxial muscles there), ventrally the line where the belly flap was cut.
    gap = rng.uniform(0.002, 0.018)
    ur0 = rng.uniform(0.44, 0.52)
    ur1 = rng.uniform(0.74, us1 - 0.06)  # room for the Γ5 ray to meet the spine before its end
    rng.uniform(0.07, 0.12)  # drawn and unused: keeps every later draw of a seed where it was
    flap = rng.uniform(0.065, 0.11) * depth
    rise = rng.uniform(0.035, 0.07) * depth  # P3 a clear ventral tip
    rng.uniform(0.01, 0.04), rng.uniform(0.008, 0.02), J(0.01)  # drawn and unused, as above

    # rib bones: dorsal end on the rib top edge, slanting forward as they go down
    n_ribs = int(rng.integers(7, 13))
    tilt = np.tan(np.deg2rad(rng.uniform(-4.0, 22.0)))
    jitter = rng.normal(0, 0.004, n_ribs)
    curves = [rng.uniform(-0.01, 0.02) for _ in range(n_ribs)]
    edge_curve = float(np.mean(curves))  # the first and last ribs bend like the rest
    tt = np.linspace(0.0, 1.0, 12)

    def rib_top(u_top: float) -> float:
        return float(spine_bottom(u_top)) + gap

    def along_rib(u_top: float, length: float, t: np.ndarray, curve: float = edge_curve) -> np.ndarray:
        """Points of a rib's line from its dorsal end at u_top, ``length`` deep, at fractions ``t``."""
        return np.column_stack([u_top + tilt * length * t + curve * np.sin(np.pi * t), rib_top(u_top) + length * t])

    # P3, the first rib's ventral end, sits a flap's width inside the ventral outline; the forward slant
    # must leave it short of the neck, so a steep first rib starts further back
    h1 = _edge_at(body, ur1, ventral=True) - flap - rib_top(ur1)
    ur1 = float(min(ur1, us1 - 0.03 - max(tilt, 0.0) * h1))
    v1 = rib_top(ur1)
    for _ in range(2):  # the outline's depth where the slanted rib meets it
        h1 = _edge_at(body, ur1 + tilt * h1, ventral=True) - flap - v1
    p3 = along_rib(ur1, h1, tt)[-1]
    v0 = rib_top(ur0)
    h0 = p3[1] - rise - v0
    for _ in range(2):  # the last rib's ventral end: above P3, and inside the flank
        h0 = min(p3[1] - rise, _edge_at(body, ur0 + tilt * h0, ventral=True) - 0.04 * depth) - v0
    q = along_rib(ur0, h0, tt)[-1]
    tops = np.linspace(ur0 + 0.02, ur1 - 0.01, n_ribs) + jitter
    top_u = np.linspace(ur0, ur1, 40)
    rtop = np.column_stack([top_u, spine_bottom(top_u) + gap])
    ribs = np.vstack([
        rtop,
        along_rib(ur1, h1, tt)[1:],  # anterior edge, the first rib: P2 down to P3
        np.linspace(p3, q, 12)[1:],  # ventral edge, the flap's cut
        along_rib(ur0, h0, np.linspace(1.0, 0.0, 21))[1:-1],  # posterior edge, the last rib: up to the top
    ])
    t10 = np.linspace(0.0, 1.0, 10)
    rib_lines = [along_rib(x, p3[1] - rib_top(x) + 0.02, t10, curve) * L for x, curve in zip(tops, curves)]

    n_vert = int(rng.integers(11, 19))
    cuts = np.sort(np.clip(np.linspace(0, 1, n_vert + 1)[1:-1] + rng.normal(0, 0.008, n_vert - 1), 0.01, 0.99))

    relief = {
        "base_mm": float(rng.uniform(24.0, 38.0)),
        "leg_mm": float(rng.uniform(22.0, 40.0) * leg),
        "shoulder_mm": float(rng.uniform(5.0, 18.0)),
        "rib_dip_mm": float(rng.uniform(4.0, 12.0)),
        "flap_thin_mm": float(rng.uniform(4.0, 12.0)),
        "spine_rise_mm": float(rng.uniform(0.0, 6.0)),
        "edge_radius_mm": float(rng.uniform(8.0, 20.0)),
    }
    # --- damage, drawn last so a damaged carcass is otherwise the same carcass.
    # A gap is never placed above the ribs, so the largest spine component
    # still roofs the Γ3 and Γ5 rays; cracks, holes and chips there are partial
    # each, but two or three at one place cut the band through in about 1 in
    # 1 000 damaged carcasses (the planner's closing joins them again).
    damage: list[Damage] = []
    if damaged:
        kinds = rng.choice(["gap", "crack", "hole", "chip"], size=int(rng.integers(1, 4)))
        for kind in kinds:
            damage.append(_draw_damage(rng, str(kind), su, stop, tau, (ur0, ur1), L))

    facts = {
        "length_mm": round(L, 1), "depth_ratio": round(depth, 3), "leg_size": round(leg, 3),
        "spine_mm": [round(us0 * L, 1), round(us1 * L, 1)], "spine_bulge_at": round(float(sb), 3),
        "ribs_mm": [round(ur0 * L, 1), round(ur1 * L, 1)], "n_ribs": n_ribs, "n_vertebrae": n_vert,
        "notch_mm": [round(notch_u * L, 1), round(notch_v * L, 1)],
        "spine_flush": flush,
        "damage": [d.kind for d in damage],
    }
    return Anatomy(
        length_mm=L, body=body * L, spine=spine * L, ribs=ribs * L,
        notch=np.array([notch_u, notch_v]) * L,
        spine_axis=top * L, spine_thickness_mm=tau * L, rib_lines=rib_lines,
        vertebra_cuts=cuts, damage=tuple(damage), relief=relief, facts=facts,
    )


def _draw_damage(rng, kind, su, stop, tau, rib_span, L) -> Damage:
    m = len(su)
    if kind == "gap":
        # a full break through the band, only in the posterior or anterior end
        lo_u, hi_u = rib_span
        # clear of where the Γ3 ray (up from P1) and the Γ5 ray (up and
        # forward from P2) meet the spine
        left = su < lo_u - 0.05
        right = su > hi_u + 0.07
        choices = np.flatnonzero(left | right)
        choices = choices[(choices > 3) & (choices < m - 4)]
        if len(choices) == 0:
            kind = "crack"
        else:
            i = int(rng.choice(choices))
            w = rng.uniform(0.004, 0.012)
            u = su[i]
            tilt = rng.uniform(-0.6, 0.6) * tau[i]
            poly = np.array([
                (u - w / 2 - tilt / 2, stop[i] - 0.01), (u + w / 2 - tilt / 2, stop[i] - 0.01),
                (u + w / 2 + tilt / 2, stop[i] + tau[i] + 0.01), (u - w / 2 + tilt / 2, stop[i] + tau[i] + 0.01),
            ])
            return Damage("gap", poly * L)
    i = int(rng.integers(6, m - 6))
    u, t0, th = su[i], stop[i], tau[i]
    if kind == "crack":
        # a wedge from the top or bottom edge through part of the band
        depth_frac = rng.uniform(0.35, 0.75)
        w = rng.uniform(0.004, 0.01)
        if rng.random() < 0.5:
            poly = np.array([(u - w, t0 - 0.01), (u + w, t0 - 0.01), (u + rng.normal(0, w), t0 + depth_frac * th)])
        else:
            poly = np.array([(u - w, t0 + th + 0.01), (u + w, t0 + th + 0.01),
                             (u + rng.normal(0, w), t0 + (1 - depth_frac) * th)])
        return Damage("crack", poly * L)
    if kind == "hole":
        r = rng.uniform(0.15, 0.32) * th
        cv = t0 + th * rng.uniform(0.4, 0.6)
        a = np.linspace(0, 2 * np.pi, 14, endpoint=False)
        rr = r * rng.uniform(0.7, 1.2, len(a))
        poly = np.column_stack([u + rr * np.cos(a) * rng.uniform(1.0, 2.0), cv + rr * np.sin(a)])
        return Damage("hole", poly * L)
    # chip: a bite out of the ventral edge
    w = rng.uniform(0.01, 0.03)
    dpt = rng.uniform(0.2, 0.45) * th
    a = np.linspace(0, np.pi, 10)
    poly = np.column_stack([u + w * np.cos(a), t0 + th + 0.01 - (dpt + 0.01) * np.sin(a)])
    return Damage("chip", poly * L)
