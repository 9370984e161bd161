"""The generator's looks: what each painter may touch."""

import numpy as np

from edge.synth import carcass_look as look


def _canvas(h=60, w=200):
    carcass = np.zeros((h, w), bool)
    carcass[10:50, 10:190] = True
    albedo = np.full((h, w, 3), 0.3, np.float32) * carcass[..., None]
    spec = np.zeros((h, w), np.float32)
    # canonical mm -> grid cells: 1 cell per mm, the carcass's u from 0 (cell 10) to 180 (cell 190)
    canon_to_grid = np.array([[1.0, 0.0, 10.0], [0.0, 1.0, 10.0]])
    return carcass, albedo, spec, canon_to_grid


def test_pale_ends_stay_on_the_carcass_near_the_shank_and_the_neck():
    painted = 0
    for seed in range(40):
        carcass, albedo, spec, c2g = _canvas()
        before = albedo.copy()
        look._paint_ends(np.random.default_rng(seed), carcass, albedo, spec, c2g, 180.0, 1.0)
        changed = np.abs(albedo - before).max(axis=2) > 1e-6
        assert not (changed & ~carcass).any()
        cols = np.nonzero(changed.any(axis=0))[0]
        if len(cols):
            painted += 1
            u = cols - 10  # canonical mm
            # at most 10 % of the length from the shank tip, 6 % from the neck end
            assert np.all((u < 0.10 * 180) | (u > (1 - 0.06) * 180 - 1))
            assert albedo[changed].mean() > 0.3  # paler than the meat it covers
    assert 10 < painted < 40  # sometimes, not always


def test_split_spine_draws_a_dark_red_canal_line_inside_the_band():
    h, w = 40, 200
    axis = np.column_stack([np.linspace(0, 199, 50), np.full(50, 10.0)])
    tau = np.full(50, 20.0)
    bone = np.array([0.7, 0.8, 0.85], np.float32)
    col = np.broadcast_to(bone, (h, w, 3)).copy()
    to_grid = lambda q: np.round(np.asarray(q) * 16).astype(np.int32)  # noqa: E731 - 1 cell per mm
    look._split_spine(np.random.default_rng(3), col, axis, tau, bone, 1.0, to_grid, h, w)
    redness = col[..., 2] - col[..., :2].mean(axis=2)
    rows = np.nonzero(redness.mean(axis=1) > 0.15)[0]
    assert len(rows) and rows.min() >= 10 + 0.3 * 20 - 4 and rows.max() <= 10 + 0.7 * 20 + 4


def test_stained_ends_darken_at_most_one_and_a_half_vertebrae_at_either_end_sometimes():
    """Generator 1.9: the last vertebra at the leg's or the neck's cut, blood-stained: darker and redder
    than the bone, within 1.5 vertebrae (plus the soft edge) of the band's end, at the stated shares."""
    from types import SimpleNamespace

    h, w = 60, 260
    axis = np.column_stack([np.linspace(30, 229, 100), np.full(100, 20.0)])  # 200 mm, posterior at the left
    tau = np.full(100, 20.0)
    cuts = np.linspace(0, 1, 11)[1:-1]  # ten vertebrae of 20 mm
    bone = np.array([0.7, 0.8, 0.85], np.float32)
    p = SimpleNamespace(meat_bgr=(0.25, 0.25, 0.6))
    to_grid = lambda q: np.round(np.asarray(q) * 16).astype(np.int32)  # noqa: E731 - 1 cell per mm
    n, seen = 300, {0: 0, 1: 0}
    for seed in range(n):
        col = np.broadcast_to(bone, (h, w, 3)).copy()
        look._stained_ends(np.random.default_rng(1000 + seed), p, col, axis, tau, cuts, 1.0, to_grid, h, w)
        changed = np.abs(col - bone).max(axis=2) > 0.02
        xs = np.nonzero(changed.any(axis=0))[0]
        posterior, anterior = xs[xs < 130], xs[xs >= 130]
        # the soft edge's blur is at most 8 mm (3 sigma 24): past 1.5 vertebrae (30 mm) by no more than that
        assert np.all(posterior <= 30 + 30 + 24) and np.all(anterior >= 229 - 30 - 24)
        assert not changed[:, 130].any()  # the middle of the band is never touched
        for end, xs_end in ((0, posterior), (1, anterior)):
            if len(xs_end):
                seen[end] += 1
                x = 30 if end == 0 else 229
                stained = col[20:40, x]
                assert stained.mean() < bone.mean() - 0.1  # darker than bone
                assert (stained[:, 2] - stained[:, :2].mean(axis=1)).mean() > 0.1  # and red
    for end, share in ((0, 0.4), (1, 0.35)):
        assert abs(seen[end] / n - share) < 3 * np.sqrt(share * (1 - share) / n)


def test_fat_beside_the_spine_lies_on_the_body_against_the_band():
    spine = np.zeros((80, 200), bool)
    spine[20:30, 20:180] = True
    body = np.zeros_like(spine)
    body[5:75, 5:195] = True
    body[spine] = False  # the painter's body class excludes the spine
    near = np.zeros_like(spine)
    near[0:58, :] = True  # within the largest patch's reach (25 mm + 2 mm ring) of the band
    seen = 0
    for seed in range(30):
        fat = look._fat_beside(np.random.default_rng(seed), spine, body, 1.0)
        assert not (fat[spine] > 0).any() and not (fat[~body] > 0).any()
        if fat.max() > 0.3:
            seen += 1
            assert (fat > 0.3)[~near].sum() == 0
    assert 0 < seen < 30


def test_edge_ribs_run_just_inside_the_rib_regions_front_and_back():
    import cv2

    from edge.synth.shapes import BREEDS, draw_anatomy

    for seed, breed in enumerate(sorted(BREEDS)):
        a = draw_anatomy(np.random.default_rng(seed), breed, False)
        poly = a.ribs.astype(np.float32)
        width_mm = 6.0
        anterior, posterior = look._edge_ribs(a.ribs, width_mm)
        for line in (anterior, posterior):
            d = np.array([cv2.pointPolygonTest(poly, (float(x), float(y)), True) for x, y in line])
            inside = d[1:-1]  # the ends touch the top and ventral edges
            assert np.all(inside > 0) and np.all(inside <= width_mm / 2 + 0.5 + 1e-6), (breed, inside.min(), inside.max())
        # the front bone is near the region's largest u, the back bone near its smallest
        assert anterior[:, 0].max() > a.ribs[:, 0].max() - width_mm
        assert posterior[:, 0].min() < a.ribs[:, 0].min() + width_mm


def test_a_trimmed_back_puts_the_spine_on_the_dorsal_edge_and_a_covered_one_inside_it():
    import cv2

    from edge.synth.shapes import BREEDS, FLUSH_SPINE_SHARE, draw_anatomy

    breeds = sorted(BREEDS)
    gaps = {True: [], False: []}
    for seed in range(200):
        a = draw_anatomy(np.random.default_rng(seed), breeds[seed % len(breeds)], False)
        body = a.body.astype(np.float32)
        # the band's dorsal line, away from its rounded ends: depth inside the body (mm, > 0 inside)
        top = a.spine_axis[10:-10]
        d = np.array([cv2.pointPolygonTest(body, (float(x), float(y)), True) for x, y in top])
        gaps[a.facts["spine_flush"]].append(np.median(d) / a.length_mm)
    flush, covered = np.array(gaps[True]), np.array(gaps[False])
    assert abs(len(flush) / 200 - FLUSH_SPINE_SHARE) < 0.12
    # the trimmed back: the dorsal outline within a trace of the band (its fat edge wobbles)
    assert np.all(flush < 0.006), flush.max()
    # a covered back: 1..2.2 % of the length of fat and meat over the band, never on it
    assert np.all(covered > 0.007), covered.min()


def test_the_rib_regions_front_and_back_edges_are_always_bone():
    """Generator 1.10: the rib cage ends at its first and last ribs, so a bone runs just inside the
    region's anterior and posterior edges on every carcass (the label's edge is never an invisible line)."""
    from types import SimpleNamespace

    import cv2

    from edge.synth.shapes import BREEDS, draw_anatomy

    p = SimpleNamespace(bone_bgr=(0.8, 0.85, 0.9), rib_contrast=1.0)
    for seed in range(24):
        a = draw_anatomy(np.random.default_rng(seed), sorted(BREEDS)[seed % len(BREEDS)], False)
        offset = -a.ribs.min(axis=0) + 10.0
        poly = a.ribs + offset
        h, w = int(poly[:, 1].max()) + 12, int(poly[:, 0].max()) + 12
        ribs = np.zeros((h, w), np.uint8)
        cv2.fillPoly(ribs, [np.round(poly * 16).astype(np.int32)], 1, cv2.LINE_8, 4)
        ribs = ribs.astype(bool)
        albedo = np.full((h, w, 3), 0.3, np.float32)
        relief = np.zeros((h, w), np.float32)
        meat = np.array([0.2, 0.2, 0.5], np.float32)
        look._paint_ribs(np.random.default_rng(100 + seed), p, a, ribs, albedo, np.zeros((h, w), np.float32),
                         relief, np.array([0.8, 0.9, 0.95], np.float32), meat, 1.0,
                         lambda q: np.round((np.asarray(q) + offset) * 16).astype(np.int32))
        bone = (np.abs(albedo - 0.3).max(axis=2) > 0.15) & ribs
        near_bone = cv2.dilate(bone.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
        # the middle of each edge (its ends touch the top and the ventral cut): 11 anterior, 19 posterior points
        for name, pts in (("anterior", poly[42:48]), ("posterior", poly[64:78])):
            hits = [near_bone[int(round(y)), int(round(x))] for x, y in pts]
            assert all(hits), (seed, name, hits)
