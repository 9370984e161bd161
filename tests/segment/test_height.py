"""The body from the height above the table (edge.segment.height) and its use by the segmenter."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from edge.bundle import CameraIntrinsics, read_bundle
from edge.cell.devices import MaskSource
from edge.config import SegmenterSection
from edge.geometry import pixel_rays, rotation_xyz
from edge.segment import SegmentError, height, refine

CAM = CameraIntrinsics(640, 360, 310.0, 311.0, 321.3, 178.6, (0.07, -0.05, 0.0003, -0.0004, 0.01, 0.02, -0.01, 0.004))


def _table_depth(cam: CameraIntrinsics, tilt=(0.06, -0.04), dist_mm=1100.0, heights=None, noise_mm=0.0, seed=0):
    """Depth along the optical axis of a tilted table plane with a height field standing on it.

    ``heights`` (h, w) mm above the table, per pixel (the simple model: the
    point seen at a pixel is the table's point along that ray lifted by the
    height along the table's normal, approximated along the ray)."""
    R = rotation_xyz(tilt[0], tilt[1], 0.0)
    n = R @ np.array([0.0, 0.0, -1.0])  # towards the camera
    d = float(n @ np.array([0.0, 0.0, dist_mm]))  # n . X = d through the point on the optical axis
    rays = pixel_rays(cam)
    g = rays[..., 0] * n[0] + rays[..., 1] * n[1] + n[2]
    hmap = np.zeros(g.shape) if heights is None else heights
    z = (d + hmap) / g  # n . (z r) - d = height
    z += np.random.default_rng(seed).normal(0.0, noise_mm, z.shape)
    return np.clip(np.rint(z), 0, 65535).astype(np.uint16), n, d


def _dome(shape, centre, radii, top_mm):
    v, u = np.mgrid[: shape[0], : shape[1]].astype(np.float64)
    r2 = ((u - centre[0]) / radii[0]) ** 2 + ((v - centre[1]) / radii[1]) ** 2
    return np.where(r2 < 1, top_mm * np.sqrt(np.clip(1 - r2, 0, 1)) ** 0.5, 0.0)


def test_table_plane_recovered_under_noise_with_a_carcass_on_it():
    dome = _dome((CAM.height, CAM.width), (300, 180), (180, 80), 90.0)
    depth, n, d = _table_depth(CAM, heights=dome, noise_mm=1.0)
    depth[::7, ::5] = 0  # holes
    plane = height.fit_table(depth, CAM)
    assert plane is not None
    angle = np.degrees(np.arccos(abs(np.dot(plane.normal, n))))
    assert angle < 0.3
    assert abs(plane.d_mm - d) < 2.0
    assert plane.normal[2] < 0 and plane.d_mm < 0  # oriented towards the camera
    assert 0.5 < plane.noise_mm < 1.5
    assert plane.threshold_mm == pytest.approx(max(height.MIN_HEIGHT_MM, height.NOISE_SIGMAS * plane.noise_mm))


def test_no_plane_without_depth():
    assert height.fit_table(np.zeros((CAM.height, CAM.width), np.uint16), CAM) is None


def test_height_on_grid_matches_the_truth_heights_and_shrinks():
    dome = _dome((CAM.height, CAM.width), (300, 180), (180, 80), 90.0)
    depth, n, d = _table_depth(CAM, heights=dome)
    plane = height.fit_table(depth, CAM)
    h, valid = height.height_on_grid(depth, CAM, plane, 100.0, 60.0, (1.0, 1.0), (400, 240))
    assert valid.all()
    assert np.abs(h - dome[60:300, 100:500]).max() < 1.5  # the depth's rounding to 1 mm
    # a shrunk grid samples the same heights at its pixels
    hs, _ = height.height_on_grid(depth, CAM, plane, 100.0, 60.0, (2.0, 2.0), (200, 120))
    assert np.abs(hs - dome[60:300:2, 100:500:2]).max() < 1.5
    # past the frame: no measurement
    _, v2 = height.height_on_grid(depth, CAM, plane, -50.0, -20.0, (1.0, 1.0), (100, 50))
    assert not v2[:20].any() and not v2[:, :50].any() and v2[20:, 50:].all()


def _fixture_scene():
    """A carcass-like dome, a clamp block pressed against its left end, a separate block and a
    crumb; the 'network' misses the dome's right tip and sees neither block."""
    shape = (CAM.height, CAM.width)
    dome = _dome(shape, (330, 180), (200, 70), 80.0)
    blocks = np.zeros(shape)
    blocks[150:210, 95:135] = 70.0  # touches the dome's left end (u ~ 130)
    blocks[20:60, 500:600] = 45.0  # apart
    blocks[300:306, 50:56] = 6.0  # a crumb on the table
    heights = np.maximum(dome, blocks)
    depth, _, _ = _table_depth(CAM, heights=heights, noise_mm=0.7, seed=4)
    truth = dome > 0
    net = truth.copy()
    net[:, 490:] = False  # the missed tip
    return depth, truth, net, blocks > 0


def test_body_from_height_adds_the_missed_tip_and_drops_the_blocks():
    depth, truth, net, blocks = _fixture_scene()
    plane = height.fit_table(depth, CAM)
    h, valid = height.height_on_grid(depth, CAM, plane, 0.0, 0.0, (1.0, 1.0), (CAM.width, CAM.height))
    planes = [np.where(net, -5.0, 5.0).astype(np.float32), np.where(net, 5.0, -5.0).astype(np.float32),
              np.full(net.shape, -9.0, np.float32), np.full(net.shape, -9.0, np.float32)]
    leads = refine.leads(planes)
    height.fuse_on_grid(leads, depth, CAM, plane, 0.0, 0.0, (1.0, 1.0))
    body = leads[0] > 0
    iou = np.count_nonzero(body & truth) / np.count_nonzero(body | truth)
    assert iou > 0.97, iou
    assert np.count_nonzero(body & blocks & ~truth) < 0.02 * np.count_nonzero(blocks & ~truth)
    assert body[:, 490:].sum() > 0.9 * truth[:, 490:].sum()  # the tip is back
    # without the 3-D points there is no fixture test: the touching clamp stays
    plain = height.body_from_height(h, valid, net, plane.threshold_mm)
    assert plain[170, 110]


def test_pushing_the_leads_is_setting_the_background_logit_by_the_margin():
    """push_leads on the leads over class 0 gives the labels of the background logit set MARGIN below
    the best other class inside the body and above it outside (where it is not already)."""
    rng = np.random.default_rng(11)
    logits = (rng.normal(0, 12, (4, 61, 83)) + rng.integers(-20, 20, (4, 1, 1))).astype(np.float32)
    logits[:, :5] = np.round(logits[:, :5])  # ties among the classes
    body = rng.random((61, 83)) < 0.5
    m = np.float32(height.LOGIT_MARGIN)
    best = logits[1:].max(axis=0)
    want = logits.copy()
    want[0] = np.where(body, np.minimum(logits[0], best - m), np.maximum(logits[0], best + m))
    leads = refine.leads(logits)
    height.push_leads(leads, body)
    got = refine.lead_labels(leads)
    assert np.array_equal(got, refine.argmax_labels(want))
    assert np.array_equal(got != 0, body)
    # where the network already agrees by more than the margin nothing moves
    calm = (best - logits[0] > m) & body | (logits[0] - best > m) & ~body
    assert np.array_equal(np.stack(leads)[:, calm], np.stack(refine.leads(logits))[:, calm])


def test_holes_in_the_depth_keep_the_network_verdict():
    depth, truth, net, _ = _fixture_scene()
    depth[100:260, 300:360] = 0
    plane = height.fit_table(depth, CAM)
    h, valid = height.height_on_grid(depth, CAM, plane, 0.0, 0.0, (1.0, 1.0), (CAM.width, CAM.height))
    body = height.body_from_height(h, valid, net, plane.threshold_mm)
    hole = ~valid
    assert np.array_equal(body[hole], net[hole])


@pytest.fixture(scope="module")
def sample(sample_bundles):
    return read_bundle(sample_bundles[0])


def test_segmenter_with_depth_on_a_sample(segmenter, sample):
    """On the other generator's sample (never trained on), the outline from the height is closer
    to the truth than the network's, and ribs and spine stay inside the body."""
    seg = MaskSource(SegmenterSection(min_rib_confidence=0.0, min_spine_confidence=0.0))._segmenter
    with_depth = seg.segment_bundle(sample)
    assert seg.last_table is not None and seg.last_table.inlier_share > 0.5
    alone = seg.segment_bundle(sample, use_depth=False)
    assert seg.last_table is None

    def iou(m):
        t = sample.truth["body"]
        return np.count_nonzero(m & t) / np.count_nonzero(m | t)

    assert iou(with_depth["body"]) > iou(alone["body"]) + 0.01
    assert iou(with_depth["body"]) > 0.98
    assert not (with_depth["ribs"] & ~with_depth["body"]).any()
    assert not (with_depth["spine"] & ~with_depth["body"]).any()


def test_segmenter_without_a_table_is_the_network_alone(segmenter, sample):
    flat = np.zeros_like(sample.depth_mm)
    got = segmenter.labels(sample.color_bgr, flat, sample.camera)
    assert segmenter.last_table is None
    assert np.array_equal(got, segmenter.labels(sample.color_bgr))


def test_config_switches_the_depth_off(sample):
    src = MaskSource(SegmenterSection(use_depth=False, min_rib_confidence=0.0, min_spine_confidence=0.0))
    src.masks_for(sample)
    assert src._segmenter.last_table is None
    src = MaskSource(SegmenterSection(min_rib_confidence=0.0, min_spine_confidence=0.0))
    src.masks_for(sample)
    assert src._segmenter.last_table is not None


def test_bad_depth_or_camera_is_refused(segmenter, sample):
    with pytest.raises(SegmentError) as e:
        segmenter.segment(sample.color_bgr, sample.depth_mm.astype(np.float32), sample.camera)
    assert e.value.code == "image_invalid"
    with pytest.raises(SegmentError):
        segmenter.segment(sample.color_bgr, sample.depth_mm[:-1], sample.camera)
    with pytest.raises(SegmentError):
        segmenter.segment(sample.color_bgr, sample.depth_mm, None)
    small = dataclasses.replace(sample.camera, width=640, height=360)
    with pytest.raises(SegmentError):
        segmenter.segment(sample.color_bgr, sample.depth_mm, small)


def test_a_large_fixture_against_the_carcass_does_not_take_the_carcass_away():
    """The blob holding most of the network's carcass stays even when a bar pressed against it is larger."""
    shape = (CAM.height, CAM.width)
    dome = _dome(shape, (250, 180), (120, 60), 70.0)
    bar = np.zeros(shape)
    bar[40:330, 365:600] = 60.0  # bigger than the carcass, touching its right end (u ~ 370)
    depth, _, _ = _table_depth(CAM, heights=np.maximum(dome, bar), noise_mm=0.7, seed=5)
    net = dome > 0
    plane = height.fit_table(depth, CAM)
    h, valid = height.height_on_grid(depth, CAM, plane, 0.0, 0.0, (1.0, 1.0), (CAM.width, CAM.height))
    body = height.body_from_height(h, valid, net, plane.threshold_mm)
    assert body[net].mean() > 0.97


def test_a_table_the_depth_does_not_see_is_no_table(segmenter, sample):
    """Depth only on the carcass (a dark or specular table): its own top must not pass for the table."""
    carcass_only = np.where(sample.truth["body"], sample.depth_mm, 0).astype(np.uint16)
    assert height.fit_table(carcass_only, sample.camera) is None  # before: a plane through the carcass's top
    got = segmenter.labels(sample.color_bgr, carcass_only, sample.camera)
    assert segmenter.last_table is None and np.array_equal(got, segmenter.labels(sample.color_bgr))


def test_a_noise_free_table_is_still_a_table():
    """A depth with no noise at all (a simulated camera, a table square to it, whole millimetres): the
    measured spread is 0, and the refit's band keeps its 1 mm floor instead of taking no point at all."""
    depth = np.full((CAM.height, CAM.width), 1100, np.uint16)
    plane = height.fit_table(depth, CAM)
    assert plane is not None
    assert abs(abs(plane.normal[2]) - 1.0) < 1e-3 and abs(abs(plane.d_mm) - 1100.0) < 1.0
