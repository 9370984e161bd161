"""The synthetic carcass generator: determinism, anatomy, depth truth and noise, damage, `edge synth`."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from edge.bundle import check_rigid, read_bundle
from edge.cli import main as edge_main
from edge.geometry import backproject, transform
from edge.planner.regions import largest_component
from edge.synth import DAMAGED_SHARE, draw_params, generate_scene
from edge.synth.raycast import bilinear
from edge.synth.scene import build_scene

try:  # the lead's planner: the real judge of "plannable" once it is in the tree
    from edge.errors import PlanError
    from edge.planner import plan_masks
except ImportError:  # pragma: no cover - before the planner landed
    plan_masks = None

N_SEEDS = 50


@pytest.fixture(scope="module")
def scenes():
    """50 scenes, colour and masks only (the training fast path)."""
    return [generate_scene(s, with_depth=False) for s in range(1000, 1000 + N_SEEDS)]


@pytest.fixture(scope="module")
def depth_scene():
    return generate_scene(77, raw_frames=True)


def _largest(mask: np.ndarray) -> np.ndarray:
    return largest_component(mask) > 0  # the planner's own reduction, as bool


def _centroid(mask: np.ndarray) -> np.ndarray:
    ys, xs = np.nonzero(mask)
    return np.array([xs.mean(), ys.mean()])


# ---------------------------------------------------------------- determinism


def test_same_seed_same_scene_and_fast_path_agrees():
    a = generate_scene(5, n_frames=3)
    b = generate_scene(5, n_frames=3)
    fast = generate_scene(5, with_depth=False)
    assert np.array_equal(a.color_bgr, b.color_bgr)
    assert np.array_equal(a.depth_mm, b.depth_mm)
    assert np.array_equal(a.T_base_camera, b.T_base_camera) and a.camera == b.camera
    assert a.meta == b.meta
    for k in ("body", "ribs", "spine", "depth_true"):
        assert np.array_equal(a.truth[k], b.truth[k]), k
    # the training fast path: same colour and masks, no depth
    assert np.array_equal(fast.color_bgr, a.color_bgr)
    for k in ("body", "ribs", "spine"):
        assert np.array_equal(fast.truth[k], a.truth[k]), k
    assert "depth_true" not in fast.truth and not fast.depth_mm.any()
    other = generate_scene(6, with_depth=False)
    assert not np.array_equal(other.truth["body"], fast.truth["body"])


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match="seed"):
        generate_scene(-1)
    with pytest.raises(ValueError, match="n_frames"):
        generate_scene(1, n_frames=0)


# ---------------------------------------------------------------- anatomy


def test_every_scene_is_plannable_and_in_the_stated_orientation(scenes):
    orientations = set()
    for b in scenes:
        t, m = b.truth, b.meta
        body, ribs, spine = _largest(t["body"]), t["ribs"], t["spine"]
        assert not (ribs & spine).any()
        for name, region in (("ribs", ribs), ("spine", spine)):
            big = _largest(region)
            assert big.sum() >= 0.02 * body.sum(), (m["seed"], name)
            assert (big & ~body).sum() <= 0.10 * big.sum(), (m["seed"], name)
        # the spec's flip rules recover the orientation the scene was drawn in
        cb, cs, cr = _centroid(body), _centroid(_largest(spine)), _centroid(_largest(ribs))
        assert (cs[1] > cb[1]) == m["flip_vertical"], m["seed"]
        assert (cr[0] < cb[0]) == m["flip_horizontal"], m["seed"]
        orientations.add((m["flip_vertical"], m["flip_horizontal"]))
        assert abs(m["rotation_deg"]) <= 20.0
        # the P7 window [u0 + L/4, u0 + L/2] has body columns
        xs = np.nonzero(body.any(axis=0))[0]
        u0, L = xs.min(), xs.max() - xs.min()
        assert body[:, int(np.ceil(u0 + L / 4)):int(u0 + L / 2) + 1].any(axis=0).all(), m["seed"]
    assert len(orientations) == 4


@pytest.mark.skipif(plan_masks is None, reason="planner not in the tree yet")
def test_the_planner_plans_every_scene_and_the_rays_reach_the_spine(scenes):
    near_spine_px = 2.5
    rays = reached = 0
    for b in scenes:
        t, m = b.truth, b.meta
        try:
            plan = plan_masks(t["body"], t["ribs"], t["spine"])
        except PlanError as exc:  # pragma: no cover - the failure message is the point
            pytest.fail(f"seed {m['seed']}: {exc.code}: {exc.message}")
        o = plan.orientation
        assert (o.flip_vertical, o.flip_horizontal) == (m["flip_vertical"], m["flip_horizontal"]), m["seed"]
        # Γ3 and Γ5 start where their rays from P1 / P2 stopped: before the spine, or (when
        # the ray passes the spine's end; a few % of scenes for Γ5) at the body outline
        dist = cv2.distanceTransform((~_largest(t["spine"])).astype(np.uint8), cv2.DIST_L2, 5)
        outside = cv2.distanceTransform(t["body"].astype(np.uint8), cv2.DIST_L2, 5)
        for curve in ("G3", "G5"):
            u, v = np.round(plan.curves[curve][0]).astype(int)
            rays += 1
            if dist[v, u] <= near_spine_px:
                reached += 1
            else:
                assert outside[v, u] <= 1.5, (m["seed"], curve, dist[v, u], outside[v, u])
        # P7 is the designed notch on the ventral edge, not some other narrowing
        notch_mm = np.array(m["anatomy"]["notch_mm"]) * m["scale"]
        assert notch_mm[0] / m["anatomy"]["length_mm"] < 0.45
    assert reached >= 0.9 * rays, (reached, rays)  # the generator's design: the cuts run to the spine


def test_damaged_spines_occur_at_the_stated_share():
    rng = np.random.default_rng(0)
    n = 2000
    share = np.mean([draw_params(rng).damaged_spine for _ in range(n)])
    assert abs(share - DAMAGED_SHARE) < 3 * np.sqrt(DAMAGED_SHARE * (1 - DAMAGED_SHARE) / n)


def test_a_damaged_spine_is_the_same_carcass_with_bone_missing():
    intact = generate_scene(21, with_depth=False, damaged_spine=False)
    broken = generate_scene(21, with_depth=False, damaged_spine=True)
    assert broken.meta["damaged_spine"] and broken.meta["anatomy"]["damage"]
    assert not intact.meta["damaged_spine"] and not intact.meta["anatomy"]["damage"]
    # the same carcass (a rim pixel may land differently: the damage dents the height field)
    assert (intact.truth["body"] ^ broken.truth["body"]).sum() <= 0.001 * intact.truth["body"].sum()
    lost = intact.truth["spine"] & ~broken.truth["spine"]
    assert lost.sum() > 20
    assert (broken.truth["spine"] & ~intact.truth["spine"]).sum() <= 5


# ---------------------------------------------------------------- camera and depth


def test_camera_is_kinect_like_above_the_table(depth_scene):
    b = depth_scene
    cam = b.camera
    assert (cam.width, cam.height) == (1280, 720)
    assert 0.44 * cam.width < cam.fx < 0.50 * cam.width and abs(cam.fy / cam.fx - 1) < 0.01
    assert max(abs(c) for c in cam.distortion) < 0.2
    check_rigid(b.T_base_camera)
    assert 1000.0 <= b.T_base_camera[2, 3] <= 1200.0
    assert b.T_base_camera[2, 2] < -0.99  # looking down at the table
    table = b.truth["depth_true"][~b.truth["body"]]
    assert 950 <= np.median(table) <= 1250


@pytest.mark.parametrize("seed", [77, 3])
def test_true_depth_lands_on_the_table_or_the_carcass(seed):
    """A pixel lifted with its true depth meets the scene's surface: depth_true is the exact depth in whole mm."""
    b = generate_scene(seed, n_frames=1)
    sb = build_scene(seed)
    d = b.truth["depth_true"]
    inner = cv2.erode(b.truth["body"].astype(np.uint8), np.ones((7, 7), np.uint8)).astype(bool)
    raised = cv2.dilate((d < np.median(d) - 8).astype(np.uint8), np.ones((41, 41), np.uint8))
    table = ~raised.astype(bool)
    R = b.T_base_camera[:3, :3]
    rng = np.random.default_rng(0)
    for region in (inner, table):
        v, u = np.nonzero(region)
        k = rng.choice(len(u), size=min(4000, len(u)), replace=False)
        px = np.column_stack([u[k], v[k]]).astype(np.float64)
        cam_pts = backproject(px, d[v[k], u[k]].astype(np.float64), b.camera)
        pts = transform(b.T_base_camera, cam_pts)
        g = sb.grid.to_grid(pts[:, :2])
        surface = bilinear(sb.height, g[:, 0], g[:, 1])
        # the vertical miss, turned into a miss along the ray (in depth units, as depth.png counts)
        ray = (cam_pts / cam_pts[:, 2:3]) @ R.T  # base-frame direction per unit of depth
        e = 0.05 / sb.grid.cell_mm
        dh_dx = (bilinear(sb.height, g[:, 0] + e, g[:, 1]) - bilinear(sb.height, g[:, 0] - e, g[:, 1])) / 0.1
        dh_dy = (bilinear(sb.height, g[:, 0], g[:, 1] + e) - bilinear(sb.height, g[:, 0], g[:, 1] - e)) / 0.1
        eu, ev = sb.grid.e_u, sb.grid.e_v
        grad = np.outer(dh_dx, eu) + np.outer(dh_dy, ev)  # base-frame xy gradient of the surface
        rate = ray[:, 2] - np.einsum("ij,ij->i", grad, ray[:, :2])
        miss_mm = np.abs(pts[:, 2] - surface) / np.abs(rate)
        # whole-mm rounding, and nothing else; the miss is measured on the surface linearised at the pixel,
        # so the few pixels where a bilinear cell's slope turns under it (a rib's or the spine's edge) may
        # read a few hundredths more
        assert np.percentile(miss_mm, 99.9) <= 0.52, np.percentile(miss_mm, 99.9)
        assert miss_mm.max() <= 0.6, miss_mm.max()
        assert np.median(np.abs(pts[:, 2] - surface)) <= 0.3


def test_averaging_the_noisy_frames_beats_one_frame(depth_scene):
    b = depth_scene
    assert len(b.raw_depth_mm) == 10
    true = b.truth["depth_true"].astype(np.float64)
    body = cv2.erode(b.truth["body"].astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool)
    avg = b.depth_mm.astype(np.float64)
    single = []
    for f in b.raw_depth_mm:
        ok = body & (f > 0)
        single.append(np.mean(np.abs(f[ok] - true[ok])))
    ok = body & (avg > 0)
    err_avg = np.mean(np.abs(avg[ok] - true[ok]))
    assert np.mean(single) > 1.8 * err_avg, (np.mean(single), err_avg)
    assert err_avg < 1.3
    # dropouts exist (holes, shadows, flying pixels rejected) but the carcass is mostly measured
    assert (b.raw_depth_mm[0] == 0).any()
    assert (b.depth_mm[b.truth["body"]] > 0).mean() > 0.97


# ---------------------------------------------------------------- edge synth


def test_edge_synth_writes_readable_bundles(tmp_path, capsys):
    out = tmp_path / "scenes"
    assert edge_main(["synth", "--out", str(out), "--count", "2", "--seed", "40", "--raw-frames", "--frames", "3"]) == 0
    for i, seed in enumerate((40, 41)):
        b = read_bundle(out / f"scene_{i:05d}")
        assert b.meta["seed"] == seed and b.meta["source"] == "synthetic"
        assert len(b.raw_depth_mm) == 3 and b.size == (1280, 720)
        assert set(b.truth) == {"body", "ribs", "spine", "depth_true"}
        again = generate_scene(seed, n_frames=3)
        assert np.array_equal(b.truth["spine"], again.truth["spine"])
        assert np.array_equal(b.depth_mm, again.depth_mm)
    # never overwrites; bad sizes are a usage error
    capsys.readouterr()
    assert edge_main(["synth", "--out", str(out), "--count", "1"]) == 2
    assert "scene_00000 already exists; choose another --out" in capsys.readouterr().err  # not "is a folder"
    for size in ("640x480", "1281x721", "1300x2000"):  # in the bundles' range, but no mode of the camera
        with pytest.raises(SystemExit) as exc:
            edge_main(["synth", "--out", str(tmp_path / "x"), "--size", size])
        assert exc.value.code == 2


def test_edge_synth_refuses_an_output_it_cannot_write_before_drawing_a_scene(tmp_path, capsys, monkeypatch):
    import edge.synth.cmd as cmd

    drawn = []
    monkeypatch.setattr(cmd, "generate_scene", lambda *a, **kw: drawn.append(a) or generate_scene(*a, **kw))
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    for out in (a_file, a_file / "sub"):
        assert edge_main(["synth", "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert "is a file" in err and "Traceback" not in err
    assert edge_main(["synth", "--out", str(tmp_path / "y"), "--frames", "101"]) == 2  # depth_NN.png: two digits
    assert "--frames must be 1..100" in capsys.readouterr().err
    assert drawn == []


def test_edge_synth_on_a_full_disk_says_so_and_keeps_the_bundles_written(tmp_path, capsys, monkeypatch):
    import errno

    import edge.synth.cmd as cmd

    real, calls = cmd.write_bundle, []

    def fills_up(bundle, target):
        calls.append(target)
        if len(calls) == 2:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(bundle, target)

    monkeypatch.setattr(cmd, "write_bundle", fills_up)
    out = tmp_path / "scenes"
    assert edge_main(["synth", "--out", str(out), "--count", "3", "--frames", "2"]) == 2
    err = capsys.readouterr().err
    assert "No space left on device; 1 of 3 written" in err and "Traceback" not in err
    assert read_bundle(out / "scene_00000").meta["seed"] == 0


def test_the_spine_deepens_towards_its_ends_in_the_stated_shares():
    """Generator 1.7: extra thickness only near the band's ends (at most a quarter of its length in),
    never more than the band's base thickness, at the posterior end in about half the carcasses and
    at the anterior end in about 40 %."""
    from edge.synth.shapes import _end_growth

    s = np.linspace(0.0, 1.0, 120)
    n, posterior, anterior = 600, 0, 0
    for k in range(n):
        extra = _end_growth(np.random.default_rng(k), s, 0.04)
        assert (extra >= 0).all() and extra.max() <= 0.04 + 1e-12
        assert np.allclose(extra[(s > 0.26) & (s < 0.74)], 0.0)
        posterior += extra[0] > 0
        anterior += extra[-1] > 0
    for seen, share in ((posterior, 0.5), (anterior, 0.4)):
        assert abs(seen / n - share) < 3 * np.sqrt(share * (1 - share) / n)


def _direction_deg(points: np.ndarray) -> float:
    """Angle from the canonical ventral direction (+v) of a line fitted through points, degrees, + forward."""
    du_per_dv = np.polyfit(points[:, 1], points[:, 0], 1)[0]
    return float(np.degrees(np.arctan(du_per_dv)))


def test_the_rib_region_ends_along_its_last_and_first_ribs():
    """Generator 1.8: the rib cage ends where its last and first bones are, so the region's posterior
    and anterior edges run along the rib lines' slant (within a few degrees, whatever the slant), and
    every rib bone's top lies between them."""
    from edge.synth.shapes import BREEDS, draw_anatomy

    slants = []
    for k in range(60):
        rng = np.random.default_rng(9000 + k)
        a = draw_anatomy(rng, list(BREEDS)[k % len(BREEDS)], damaged=False)
        poly = a.ribs  # 40 top, 11 anterior, 11 ventral, 19 posterior points (carcass_look._edge_ribs)
        assert len(poly) == 81
        anterior, posterior = poly[39:51], np.vstack([poly[61:], poly[:1]])
        ribs = np.array([_direction_deg(line) for line in a.rib_lines])
        slants.append(np.median(ribs))
        for edge in (anterior, posterior):
            assert abs(_direction_deg(edge) - np.median(ribs)) < 4.0, (k, _direction_deg(edge), ribs)
        contour = np.round(poly * 10).astype(np.int32).reshape(-1, 1, 2)
        for line in a.rib_lines:
            top = tuple(float(x) * 10 for x in line[0] + (0.0, 1.0))  # a mm below the bone's dorsal end
            assert cv2.pointPolygonTest(contour, top, False) >= 0, (k, line[0])
    assert min(slants) < 0.0 < 15.0 < max(slants)  # square, backward and forward ribs all occur
