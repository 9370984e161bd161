"""The Kinect adapter against the pyk4a 1.5.0 stand-in (tests/camera/fake_pyk4a.py)."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import numpy as np
import pytest

from edge.bundle import read_bundle
from edge.camera.base import CameraError
from edge.camera.factory import open_camera
from edge.camera.kinect import KinectCamera
from tests.camera.scenes import kinect_scene, truth_depth
from tests.conftest import REPO

FAST = dict(color_resolution="720p", frame_timeout_ms=100)


def handeye_file(tmp_path):
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = (412.0, 280.5, 1190.0)
    p = tmp_path / "handeye.json"
    p.write_text(json.dumps({"T_base_camera": T.tolist()}))
    return p, T


def test_importing_the_camera_package_never_imports_pyk4a():
    code = ("import sys; import edge.camera, edge.camera.factory, edge.camera.kinect, edge.camera.replay, "
            "edge.camera.synthetic; print('pyk4a' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"


def test_sdk_missing_is_explained(monkeypatch):
    monkeypatch.setitem(sys.modules, "pyk4a", None)  # import pyk4a -> ImportError, as without libk4a
    with pytest.raises(CameraError) as err:
        open_camera("kinect")
    assert err.value.code == "camera_sdk_missing"
    assert "libk4a" in err.value.message and "pip install" in err.value.message


def test_device_missing(k4a):
    k4a.RIG.devices = []
    with pytest.raises(CameraError) as err:
        open_camera("kinect", **FAST)
    assert err.value.code == "camera_missing"
    assert "USB" in err.value.message


def test_device_in_use_fails_to_open(k4a):
    k4a.RIG.devices[0].in_use = True
    with pytest.raises(CameraError) as err:
        open_camera("kinect", **FAST)
    assert err.value.code == "camera_open_failed"


def test_capture_writes_a_bundle_with_the_factory_calibration(k4a, tmp_path):
    he, T = handeye_file(tmp_path)
    cam = open_camera("kinect", handeye_path=str(he), keep_raw_frames=True, **FAST)
    try:
        bundle = cam.capture(tmp_path / "cycle_0001")
    finally:
        cam.close()
    dev = k4a.RIG.devices[0]
    # the mode asked of the SDK: 720p BGRA, WFOV unbinned at its 15 fps ceiling, synchronised
    cfg = dev.started_config
    assert cfg.color_resolution == k4a.ColorResolution.RES_720P
    assert cfg.color_format == k4a.ImageFormat.COLOR_BGRA32
    assert cfg.depth_mode == k4a.DepthMode.WFOV_UNBINNED and cfg.camera_fps == k4a.FPS.FPS_15
    assert cfg.synchronized_images_only
    assert dev.log == ["start", "stop"]
    assert dev.captures_served == 2 + 10  # stale queued captures dropped, then N = 10

    back = read_bundle(tmp_path / "cycle_0001")
    assert back.path == bundle.path
    s = 1280 / 3840
    p = dev.color_params_4k
    assert (back.camera.width, back.camera.height) == (1280, 720)
    # K4A's colour parameters begin cx cy fx fy; all four, as the fake's fx and fy differ
    assert (back.camera.fx, back.camera.fy, back.camera.cx, back.camera.cy) == pytest.approx(
        (p[2] * s, p[3] * s, p[0] * s, p[1] * s))
    # OpenCV order k1 k2 p1 p2 k3 k4 k5 k6 from K4A's cx cy fx fy k1..k6 codx cody p2 p1
    assert back.camera.distortion == pytest.approx((p[4], p[5], p[13], p[12], p[6], p[7], p[8], p[9]))
    np.testing.assert_allclose(back.T_base_camera, T)
    assert len(back.raw_depth_mm) == 10
    assert back.color_bgr.shape == (720, 1280, 3) and back.color_bgr[360, 640].tolist() == [60, 70, 180]
    # depth.png is the average of the raw frames, not one of them
    assert not np.array_equal(back.depth_mm, back.raw_depth_mm[0])
    assert back.meta["serial"] == dev.serial and back.meta["handeye"] == str(he)
    assert back.meta["temperature_c"] == 27.5 and "temperature_warning" not in back.meta  # internal, warm: fine
    assert back.meta["depth_mode"] == "WFOV_UNBINNED" and back.meta["n_frames"] == 10


def test_averaged_depth_is_closer_to_the_truth_than_one_frame(k4a, tmp_path):
    with KinectCamera(**FAST) as cam:
        bundle = cam.capture(tmp_path / "b")
    truth, body = truth_depth(1280, 720)
    inner = body & (np.abs(np.gradient(truth)[1]) < 1)  # away from the edge
    one = np.abs(k4a.RIG.devices[0].scene(5, 1280, 720)[1][inner].astype(float) - truth[inner]).mean()
    avg = np.abs(bundle.depth_mm[inner].astype(float) - truth[inner]).mean()
    assert avg < 0.5 * one


def test_cold_device_temperature_is_logged_with_a_warning(k4a, tmp_path):
    k4a.RIG.devices[0].temperature_c = 4.0  # a chilled cutting room
    with open_camera("kinect", n_frames=3, **FAST) as cam:
        b = cam.capture(tmp_path / "b")
        assert cam.info()["temperature_c"] == 4.0
    assert b.meta["temperature_c"] == 4.0 and "rated" in b.meta["temperature_warning"]


def test_a_warm_unit_in_a_warm_room_is_no_warning(k4a, tmp_path):
    """The reading is internal: 29 °C is a healthy unit at room temperature, not one outside its 10..25 °C
    ambient rating (before: warned on every capture)."""
    k4a.RIG.devices[0].temperature_c = 29.0
    with open_camera("kinect", n_frames=3, **FAST) as cam:
        b = cam.capture(tmp_path / "b")
    assert b.meta["temperature_c"] == 29.0 and "temperature_warning" not in b.meta


def test_temperature_unknown_does_not_stop_a_capture(k4a, tmp_path):
    k4a.RIG.devices[0].temperature_c = None
    with open_camera("kinect", n_frames=3, **FAST) as cam:
        b = cam.capture(tmp_path / "b")
    assert b.meta["temperature_c"] is None


def test_frame_timeout(k4a, tmp_path):
    k4a.RIG.devices[0].stall_after = 5
    cam = open_camera("kinect", color_resolution="720p", frame_timeout_ms=40)
    t0 = time.monotonic()
    with pytest.raises(CameraError) as err:
        cam.capture(tmp_path / "b")
    assert err.value.code == "capture_timeout" and "40 ms" in err.value.message
    assert time.monotonic() - t0 < 2.0
    assert not (tmp_path / "b").exists()  # nothing half-written
    cam.close()


def test_device_unplugged_mid_capture(k4a, tmp_path):
    k4a.RIG.devices[0].unplug_after = 7
    with open_camera("kinect", **FAST) as cam:
        with pytest.raises(CameraError) as err:
            cam.capture(tmp_path / "b")
        assert err.value.code == "camera_lost"
        with pytest.raises(CameraError) as err:
            cam.capture(tmp_path / "c")
        assert err.value.code == "camera_lost"
    assert not (tmp_path / "b").exists() and not list(tmp_path.glob(".b.*"))


def test_reopen_after_the_device_is_back(k4a, tmp_path):
    k4a.RIG.devices[0].unplug_after = 3
    cam = open_camera("kinect", n_frames=3, **FAST)
    with pytest.raises(CameraError) as err:
        cam.capture(tmp_path / "a")
    assert err.value.code == "camera_lost" and not cam.info()["open"]
    with pytest.raises(CameraError) as err:
        cam.open()  # still unplugged
    assert err.value.code == "camera_missing"
    k4a.RIG.devices.append(k4a.SimDevice(scene=kinect_scene))  # plugged back in
    cam.open()
    assert cam.capture(tmp_path / "b").meta["n_frames"] == 3
    cam.close()


def test_black_colour_and_dead_depth_are_faults(k4a, tmp_path):
    dev = k4a.RIG.devices[0]
    scene = dev.scene
    dev.scene = lambda i, w, h: (np.zeros((h, w, 3), np.uint8), scene(i, w, h)[1])
    with open_camera("kinect", n_frames=3, **FAST) as cam:
        with pytest.raises(CameraError) as err:
            cam.capture(tmp_path / "b")
    assert err.value.code == "color_black"
    dev.scene = lambda i, w, h: (scene(i, w, h)[0], np.zeros((h, w), np.uint16))
    with open_camera("kinect", n_frames=3, **FAST) as cam:
        with pytest.raises(CameraError) as err:
            cam.capture(tmp_path / "c")
    assert err.value.code == "depth_all_invalid"


def test_capture_refuses_to_overwrite_an_existing_bundle(k4a, tmp_path):
    (tmp_path / "b").mkdir()
    with open_camera("kinect", n_frames=2, min_valid=2, **FAST) as cam:
        with pytest.raises(CameraError) as err:
            cam.capture(tmp_path / "b")
    assert err.value.code == "bundle_write_failed"


@pytest.mark.parametrize("options, word", [
    ({"color_resolution": "3072p"}, "larger than a bundle"),
    ({"color_resolution": "8k"}, "color_resolution"),
    ({"depth_mode": "PASSIVE_IR"}, "depth_mode"),
    ({"fps": 30}, "fps"),  # WFOV unbinned tops at 15
    ({"n_frames": 0}, "n_frames"),
    ({"frame_timeout_ms": 0}, "frame_timeout_ms"),
    ({"exposure": 3}, "unknown option"),
])
def test_bad_options_are_refused_before_touching_the_device(k4a, options, word):
    with pytest.raises(CameraError) as err:
        open_camera("kinect", **options)
    assert err.value.code == "camera_config_invalid" and word in err.value.message
    assert k4a.RIG.devices[0].log == []


def test_nfov_at_30_fps_and_info(k4a, tmp_path):
    with open_camera("kinect", depth_mode="NFOV_UNBINNED", **FAST) as cam:
        info = cam.info()
    assert k4a.RIG.devices[0].started_config.camera_fps == k4a.FPS.FPS_30
    assert info["mode"] == {"color_resolution": "720p", "depth_mode": "NFOV_UNBINNED", "fps": 30, "n_frames": 10}
    assert info["serial"] == k4a.RIG.devices[0].serial and info["handeye"] == "none"


def test_bad_handeye_file(k4a, tmp_path):
    p = tmp_path / "handeye.json"
    p.write_text(json.dumps({"T_base_camera": (2 * np.eye(4)).tolist()}))
    with pytest.raises(CameraError) as err:
        open_camera("kinect", handeye_path=str(p), **FAST)
    assert err.value.code == "handeye_invalid" and "rigid" in err.value.message
    with pytest.raises(CameraError) as err:
        open_camera("kinect", handeye_path=str(tmp_path / "nope.json"), **FAST)
    assert err.value.code == "handeye_invalid"


def test_capture_before_open(k4a, tmp_path):
    with pytest.raises(CameraError) as err:
        KinectCamera(**FAST).capture(tmp_path / "b")
    assert err.value.code == "camera_not_open"


def test_the_next_capture_opens_a_lost_kinect_again_once_it_is_back(k4a, tmp_path):
    # the cell never calls open() again: the capture after the operator's reset does
    k4a.RIG.devices[0].unplug_after = 3
    cam = open_camera("kinect", n_frames=3, **FAST)
    with pytest.raises(CameraError):
        cam.capture(tmp_path / "a")
    with pytest.raises(CameraError) as err:
        cam.capture(tmp_path / "b")  # still unplugged
    assert err.value.code == "camera_lost" and "does not open again" in err.value.message
    k4a.RIG.devices.append(k4a.SimDevice(scene=kinect_scene))  # plugged back in
    assert cam.capture(tmp_path / "c").meta["n_frames"] == 3
    cam.close()


def test_a_different_kinect_is_not_taken_for_the_lost_one(k4a, tmp_path):
    k4a.RIG.devices[0].unplug_after = 3
    cam = open_camera("kinect", n_frames=3, **FAST)
    with pytest.raises(CameraError):
        cam.capture(tmp_path / "a")
    k4a.RIG.devices.append(k4a.SimDevice(scene=kinect_scene, serial="000999999999"))
    with pytest.raises(CameraError) as err:
        cam.capture(tmp_path / "b")
    assert err.value.code == "camera_lost" and "another Kinect" in err.value.message
    assert not (tmp_path / "b").exists()
