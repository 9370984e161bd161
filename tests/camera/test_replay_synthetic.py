"""The replay and synthetic cameras, the frame checks and the factory."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from edge.bundle import read_bundle
from edge.camera import checks
from edge.camera.base import Camera, CameraError
from edge.camera.factory import KINDS, make_camera, open_camera
from edge.camera.synthetic import parse_failures
from tests.camera.scenes import scene_fn, truth_depth

SMALL = dict(size=(1280, 720), scene_fn=scene_fn)


# ---------------------------------------------------------------- replay


def recorded(tmp_path, n=3):
    """n recorded bundles written by the synthetic camera, as a replay folder."""
    folder = tmp_path / "recorded"
    with open_camera("synthetic", seed=40, keep_raw_frames=True, n_frames=4, min_valid=3, **SMALL) as cam:
        for i in range(n):
            cam.capture(folder / f"2024-05-0{i + 1}T08-00")
    return folder


def test_replay_serves_bundles_in_sorted_order_then_is_exhausted(tmp_path):
    folder = recorded(tmp_path)
    (folder / "notes").mkdir()  # not a bundle: skipped
    cam = open_camera("replay", folder=str(folder))
    served = [cam.capture(tmp_path / "out" / f"c{i}") for i in range(3)]
    assert [b.meta["seed"] for b in served] == [40, 41, 42]
    assert [b.meta["replay_of"].rsplit("/", 1)[1] for b in served] == sorted(p.name for p in folder.iterdir())[:3]
    with pytest.raises(CameraError) as err:
        cam.capture(tmp_path / "out" / "c3")
    assert err.value.code == "replay_exhausted"
    again = read_bundle(tmp_path / "out" / "c1")
    orig = read_bundle(folder / "2024-05-02T08-00")
    np.testing.assert_array_equal(again.depth_mm, orig.depth_mm)
    np.testing.assert_array_equal(again.color_bgr, orig.color_bgr)
    assert len(again.raw_depth_mm) == 4 and again.truth is not None
    assert cam.info()["mode"]["served"] == 3


def test_replay_loops_when_asked(tmp_path):
    folder = recorded(tmp_path, n=2)
    with open_camera("replay", folder=folder, loop=True, keep_raw_frames=False) as cam:
        seeds = [cam.capture(tmp_path / "out" / f"c{i}").meta["seed"] for i in range(5)]
    assert seeds == [40, 41, 40, 41, 40]
    assert read_bundle(tmp_path / "out" / "c0").raw_depth_mm == ()


def test_replay_reaverages_from_the_raw_frames(tmp_path):
    folder = recorded(tmp_path, n=1)
    with open_camera("replay", folder=folder, reaverage=True, min_valid=4, outlier_mm=8.0) as cam:
        strict = cam.capture(tmp_path / "strict")
    orig = read_bundle(next(folder.iterdir()))
    assert np.count_nonzero(strict.depth_mm) < np.count_nonzero(orig.depth_mm)


def test_replay_of_the_spec_samples(sample_bundles, tmp_path):
    folder = tmp_path / "samples"
    folder.mkdir()
    for p in sample_bundles:
        shutil.copytree(p, folder / p.name)
    with open_camera("replay", folder=folder) as cam:
        for i, p in enumerate(sample_bundles):
            b = cam.capture(tmp_path / "out" / str(i))
            assert b.meta["replay_of"].endswith(p.name)
            np.testing.assert_array_equal(b.depth_mm, read_bundle(p).depth_mm)


def test_replay_faults(tmp_path):
    with pytest.raises(CameraError) as err:
        open_camera("replay", folder=tmp_path / "none")
    assert err.value.code == "replay_empty"
    (tmp_path / "empty").mkdir()
    with pytest.raises(CameraError) as err:
        open_camera("replay", folder=tmp_path / "empty")
    assert err.value.code == "replay_empty"
    folder = recorded(tmp_path, n=2)
    first = sorted(folder.iterdir())[0]
    (first / "camera.json").write_text("{not json")
    with open_camera("replay", folder=folder) as cam:
        with pytest.raises(CameraError) as err:
            cam.capture(tmp_path / "out" / "a")
        assert err.value.code == "replay_bundle_invalid" and "camera.json" in err.value.message
        assert cam.capture(tmp_path / "out" / "b").meta["seed"] == 41  # the next one still serves


def test_replay_of_a_recorded_black_frame_faults_as_it_did(tmp_path):
    folder = tmp_path / "rec"
    with open_camera("synthetic", **SMALL) as cam:
        b = cam.capture(folder / "a")
    import cv2
    cv2.imwrite(str(folder / "a" / "color.png"), np.zeros_like(b.color_bgr))
    with open_camera("replay", folder=folder) as cam:
        with pytest.raises(CameraError) as err:
            cam.capture(tmp_path / "out")
    assert err.value.code == "color_black"


def test_replay_of_a_bundle_whose_averaged_depth_is_empty_faults(tmp_path):
    """No raw frames to judge, a depth.png without a valid pixel: the averaged depth's own check must say so
    (before, only the raw frames' check was tested; without it such a bundle was served and planned)."""
    folder = tmp_path / "rec"
    with open_camera("synthetic", **SMALL, keep_raw_frames=False) as cam:
        b = cam.capture(folder / "a")
    assert not b.raw_depth_mm
    import cv2
    cv2.imwrite(str(folder / "a" / "depth.png"), np.zeros_like(b.depth_mm))
    with open_camera("replay", folder=folder) as cam:
        with pytest.raises(CameraError) as err:
            cam.capture(tmp_path / "out")
    assert err.value.code == "depth_all_invalid"


# ---------------------------------------------------------------- synthetic


def test_synthetic_averages_raw_frames_and_advances_seeds(tmp_path):
    with open_camera("synthetic", seed=7, keep_raw_frames=True, **SMALL) as cam:
        a = cam.capture(tmp_path / "a")
        b = cam.capture(tmp_path / "b")
        assert cam.info()["mode"]["next_seed"] == 9
    assert (a.meta["seed"], b.meta["seed"]) == (7, 8)
    assert not np.array_equal(a.color_bgr, b.color_bgr)
    truth, body = truth_depth(1280, 720)
    inner = body & (np.abs(np.gradient(truth)[1]) < 1)
    err_avg = np.abs(a.depth_mm[inner].astype(float) - truth[inner]).mean()
    err_one = np.abs(a.raw_depth_mm[0][inner].astype(float) - truth[inner]).mean()
    assert err_avg < 0.5 * err_one
    assert not a.depth_mm[:72, :128].any()  # the scene's hole stays a hole
    back = read_bundle(tmp_path / "a")
    assert back.truth is not None and back.truth["body"].sum() == body.sum()
    assert back.meta["source"] == "synthetic" and back.meta["injected_failure"] is None


@pytest.mark.parametrize("mode, code", [("black", "color_black"), ("saturated", "color_saturated"),
                                        ("no_depth", "depth_all_invalid"), ("timeout", "capture_timeout"),
                                        ("lost", "camera_lost")])
def test_synthetic_injected_failures(tmp_path, mode, code):
    with open_camera("synthetic", failures=f"{mode}@1", timeout_delay_ms=5, n_frames=3, min_valid=2,
                     **SMALL) as cam:
        cam.capture(tmp_path / "0")
        with pytest.raises(CameraError) as err:
            cam.capture(tmp_path / "1")
        assert err.value.code == code
        assert not (tmp_path / "1").exists()
        if mode == "lost":  # unplugged stays unplugged
            with pytest.raises(CameraError):
                cam.capture(tmp_path / "2")
        else:
            assert cam.capture(tmp_path / "2").meta["seed"] == 2


def test_failure_specs():
    assert parse_failures(None) == (None, {})
    assert parse_failures("black") == ("black", {})
    assert parse_failures("black@2, timeout@5") == (None, {2: "black", 5: "timeout"})
    assert parse_failures({"3": "lost"}) == (None, {3: "lost"})
    for bad in ("smoke@1", "black@x", "black@-1", 42):
        with pytest.raises(CameraError) as err:
            parse_failures(bad)
        assert err.value.code == "camera_config_invalid"


def test_synthetic_with_the_project_generator(tmp_path):
    synth = pytest.importorskip("edge.synth")
    if not hasattr(synth, "generate_scene"):
        pytest.skip("edge.synth.generate_scene has not landed yet")
    with open_camera("synthetic", seed=0, n_frames=4, min_valid=3) as cam:
        b = cam.capture(tmp_path / "g")
    back = read_bundle(tmp_path / "g")
    assert back.size == (1280, 720) and back.truth is not None and b.meta["seed"] == 0
    assert np.count_nonzero(back.depth_mm) > 0.5 * back.depth_mm.size


# ---------------------------------------------------------------- checks and factory


def test_colour_checks():
    ok = np.full((720, 1280, 3), 90, np.uint8)
    assert checks.color_problem(ok, (1280, 720)) is None
    dim = np.full((720, 1280, 3), 3, np.uint8)
    dim[300:310, 300:310] = 200  # a few bright pixels do not make a black image usable
    assert checks.color_problem(dim, (1280, 720))[0] == "color_black"
    blown = np.full((720, 1280, 3), 255, np.uint8)
    blown[:200] = 100
    assert checks.color_problem(blown, (1280, 720))[0] == "color_saturated"
    assert checks.color_problem(ok[:, :, :2], (1280, 720))[0] == "frame_malformed"
    assert checks.color_problem(ok, (1920, 1080))[0] == "frame_malformed"


def test_depth_checks():
    d = np.zeros((720, 1280), np.uint16)
    assert checks.depth_problem(d)[0] == "depth_all_invalid"
    d[:72] = 1000  # 10% valid
    assert checks.depth_problem(d) is None
    assert checks.depth_problem(d, min_fraction=0.5)[0] == "depth_all_invalid"
    assert checks.raw_depth_problem(np.zeros((3, 720, 1280), np.uint16), (1280, 720))[0] == "depth_all_invalid"
    assert checks.raw_depth_problem(np.zeros((3, 720, 1280), np.float32), (1280, 720))[0] == "frame_malformed"


def test_factory():
    assert set(KINDS) == {"kinect", "replay", "synthetic"}
    with pytest.raises(CameraError) as err:
        open_camera("webcam")
    assert err.value.code == "camera_config_invalid" and "kinect" in err.value.message
    with pytest.raises(CameraError) as err:
        make_camera("replay")
    assert err.value.code == "camera_config_invalid" and "folder" in err.value.message
    with pytest.raises(CameraError) as err:
        make_camera("synthetic", sead=3)
    assert "sead" in err.value.message
    cam = make_camera("synthetic", **SMALL)
    assert isinstance(cam, Camera)
    with pytest.raises(CameraError) as err:
        cam.capture("/nonexistent/never")
    assert err.value.code == "camera_not_open"
