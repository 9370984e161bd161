"""Frame bundle reader and writer (BUNDLE.md): every malformed case refused with its file named."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from edge.bundle import BundleError, CameraIntrinsics, FrameBundle, read_bundle, write_bundle


def make_bundle(w=1280, h=720, truth=True) -> FrameBundle:
    rng = np.random.default_rng(0)
    color = rng.integers(0, 255, (h, w, 3), dtype=np.uint8)
    depth = rng.integers(900, 1200, (h, w), dtype=np.uint16)
    cam = CameraIntrinsics(w, h, 600.0, 600.0, w / 2, h / 2, (0.1, -0.05, 0.0, 0.0, 0.01, 0.02, -0.01, 0.003))
    T = np.eye(4)
    T[:3, 3] = [1500.0, 900.0, 1050.0]
    masks = {k: rng.random((h, w)) > 0.5 for k in ("body", "ribs", "spine")}
    return FrameBundle(color, depth, cam, T, {"seed": 0}, (depth, depth), masks if truth else None)


@pytest.fixture()
def bundle_dir(tmp_path) -> Path:
    return write_bundle(make_bundle(), tmp_path / "b")


def test_round_trip(bundle_dir):
    b0 = make_bundle()
    b = read_bundle(bundle_dir)
    assert np.array_equal(b.color_bgr, b0.color_bgr) and np.array_equal(b.depth_mm, b0.depth_mm)
    assert b.camera == b0.camera and np.allclose(b.T_base_camera, b0.T_base_camera)
    assert len(b.raw_depth_mm) == 2 and b.meta == {"seed": 0}
    assert all(np.array_equal(b.truth[k], b0.truth[k]) for k in ("body", "ribs", "spine"))


def test_writer_refuses_to_overwrite_and_leaves_no_temp(tmp_path, bundle_dir):
    with pytest.raises(FileExistsError):
        write_bundle(make_bundle(), bundle_dir)
    assert [p.name for p in bundle_dir.parent.iterdir()] == ["b"]


def test_writer_leaves_nothing_when_it_fails(tmp_path):
    bad = make_bundle()
    object.__setattr__(bad, "meta", {"x": object()})  # json falls back to str(): still writes
    write_bundle(bad, tmp_path / "ok")
    circular: dict = {}
    circular["self"] = circular  # fails in json.dumps, after the images are in the temp folder
    broken = FrameBundle(bad.color_bgr, bad.depth_mm, bad.camera, bad.T_base_camera, meta=circular)
    with pytest.raises(ValueError, match="Circular"):
        write_bundle(broken, tmp_path / "broken")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ok"]  # the temp folder, images and all, removed


@pytest.mark.parametrize("what, words", [("raw_size", "raw depth frame 0"), ("raw_dtype", "raw depth frame 0"),
                                         ("raw_count", "at most 100"), ("truth_size", "truth body"),
                                         ("truth_name", "no reader reads it")])
def test_writer_refuses_what_the_reader_would_refuse_or_drop(tmp_path, what, words):
    """A capture is evidence: one written that no tool can open again, or read back with frames missing, is
    lost (before: written, then refused by read_bundle, or depth_100.png and on silently never read)."""
    b = make_bundle()
    h, w = b.depth_mm.shape
    raw = {"raw_size": (np.zeros((h - 20, w), np.uint16),), "raw_dtype": (np.zeros((h, w), np.uint8),),
           "raw_count": (b.depth_mm,) * 101}.get(what, ())
    truth = dict(b.truth)
    if what == "truth_size":
        truth["body"] = truth["body"][:-20]
    if what == "truth_name":
        truth["bones"] = truth["body"]
    with pytest.raises(ValueError, match=words):
        write_bundle(FrameBundle(b.color_bgr, b.depth_mm, b.camera, b.T_base_camera, raw_depth_mm=raw,
                                 truth=truth), tmp_path / "b")
    assert not list(tmp_path.iterdir())


def _expect(folder: Path, file: str, words: str):
    with pytest.raises(BundleError) as e:
        read_bundle(folder)
    assert e.value.file == file, str(e.value)
    assert words in str(e.value), str(e.value)


@pytest.mark.parametrize("name", ["color.png", "depth.png", "camera.json", "handeye.json"])
def test_missing_file(bundle_dir, name):
    (bundle_dir / name).unlink()
    _expect(bundle_dir, name, "missing")


def test_size_mismatch(bundle_dir):
    small = np.zeros((700, 1280), np.uint16)
    cv2.imwrite(str(bundle_dir / "depth.png"), small)
    _expect(bundle_dir, "depth.png", "does not match 1280x720")


def test_depth_of_wrong_bit_depth(bundle_dir):
    cv2.imwrite(str(bundle_dir / "depth.png"), np.zeros((720, 1280), np.uint8))
    _expect(bundle_dir, "depth.png", "8-bit, expected 16-bit")


def test_color_of_wrong_bit_depth(bundle_dir):
    cv2.imwrite(str(bundle_dir / "color.png"), np.zeros((720, 1280, 3), np.uint16))
    _expect(bundle_dir, "color.png", "16-bit, expected 8-bit")


def test_color_with_one_channel(bundle_dir):
    cv2.imwrite(str(bundle_dir / "color.png"), np.zeros((720, 1280), np.uint8))
    _expect(bundle_dir, "color.png", "channel")


def test_truncated_png(bundle_dir):
    data = (bundle_dir / "color.png").read_bytes()
    (bundle_dir / "color.png").write_bytes(data[: len(data) // 3])
    _expect(bundle_dir, "color.png", "truncated PNG (ends inside its IDAT chunk)")


@pytest.mark.parametrize("damage,words", [
    (lambda d: d[:-12], "truncated PNG (no IEND chunk)"),
    (lambda d: d[:60] + bytes([d[60] ^ 0x10]) + d[61:], "CRC error in its IDAT chunk"),
    (lambda d: d[:12] + b"IDAT" + d[16:], "first chunk IDAT, not IHDR"),
])
def test_damaged_png_is_refused_before_libpng_sees_it(bundle_dir, capfd, damage, words):
    data = (bundle_dir / "depth.png").read_bytes()
    (bundle_dir / "depth.png").write_bytes(damage(data))
    _expect(bundle_dir, "depth.png", words)
    # libpng writes its own complaints to the process's stderr: none may precede the clear message
    assert capfd.readouterr().err == ""


def test_errors_name_the_file_after_a_prefix(bundle_dir):
    (bundle_dir / "color.png").write_bytes(b"not a png")
    with pytest.raises(BundleError) as e:
        read_bundle(bundle_dir, prefix="plant/b/")
    assert e.value.file == "plant/b/color.png" and str(e.value) == "plant/b/color.png: not a PNG file"


def test_not_a_png(bundle_dir):
    (bundle_dir / "depth.png").write_bytes(b"JFIF not a png at all")
    _expect(bundle_dir, "depth.png", "not a PNG")


def test_malformed_json(bundle_dir):
    (bundle_dir / "camera.json").write_text('{"width": 1280, "height": ')
    _expect(bundle_dir, "camera.json", "malformed JSON")


@pytest.mark.parametrize("patch,words", [
    ({"fx": -1.0}, "'fx' must be positive"),
    ({"fy": "600"}, "'fy' must be a finite number"),
    ({"width": 1281.5}, "'width' must be a positive integer"),
    ({"distortion": {"model": "rational", "coeffs": [0.0] * 5}}, "8 finite numbers"),
    ({"distortion": {"model": "brown", "coeffs": [0.0] * 8}}, "'distortion' must be"),
    ({"cx": -1e12}, "'cx' = -1e+12 px lies outside the image"),  # before: accepted
    ({"cy": 1e12}, "'cy' = 1e+12 px lies outside the image"),
])
def test_bad_camera_values(bundle_dir, patch, words):
    cam = json.loads((bundle_dir / "camera.json").read_text())
    cam.update(patch)
    (bundle_dir / "camera.json").write_text(json.dumps(cam))
    _expect(bundle_dir, "camera.json", words)


def test_camera_size_other_than_images(bundle_dir):
    cam = json.loads((bundle_dir / "camera.json").read_text())
    cam.update(width=1920, height=1080)
    (bundle_dir / "camera.json").write_text(json.dumps(cam))
    _expect(bundle_dir, "color.png", "does not match 1920x1080")


def test_non_rigid_transform(bundle_dir):
    T = np.eye(4)
    T[0, 0] = 1.2  # a scale is not a rigid motion
    (bundle_dir / "handeye.json").write_text(json.dumps({"T_base_camera": T.tolist()}))
    _expect(bundle_dir, "handeye.json", "not a rigid transform")


def test_reflection_is_not_rigid(bundle_dir):
    T = np.diag([1.0, 1.0, -1.0, 1.0])
    (bundle_dir / "handeye.json").write_text(json.dumps({"T_base_camera": T.tolist()}))
    _expect(bundle_dir, "handeye.json", "det=-1")


@pytest.mark.parametrize("value,words", [
    ([[1, 0, 0], [0, 1, 0], [0, 0, 1]], "4x4"),
    ("eye", "4x4"),
    ([["1", "0", "0", "1e3"], ["0", "1", "0", "0"], ["0", "0", "1", "0"], ["0", "0", "0", "1"]], "array of numbers"),
    ([[True, False, False, False], [False, True, False, False], [False, False, True, False],
      [False, False, False, True]], "array of numbers"),  # before: both read as a rigid transform
    ([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 1, 1]], "last row"),
])
def test_bad_transform_shapes(bundle_dir, value, words):
    (bundle_dir / "handeye.json").write_text(json.dumps({"T_base_camera": value}))
    _expect(bundle_dir, "handeye.json", words)


def test_bad_raw_frame_and_truth_named(bundle_dir):
    cv2.imwrite(str(bundle_dir / "depth_01.png"), np.zeros((720, 1280), np.uint8))
    _expect(bundle_dir, "depth_01.png", "bit depth")


def test_bad_truth_mask_named_with_its_folder(bundle_dir):
    (bundle_dir / "truth" / "ribs.png").unlink()
    _expect(bundle_dir, "truth/ribs.png", "missing")


def test_resolution_outside_kinect_modes(tmp_path, bundle_dir):
    with pytest.raises(ValueError, match="outside the bundle sizes"):  # the writer refuses what no reader takes
        write_bundle(make_bundle(640, 480, truth=False), tmp_path / "small")
    assert not (tmp_path / "small").exists() and not list(tmp_path.glob(".small.*"))
    cam = json.loads((bundle_dir / "camera.json").read_text())
    cam.update(width=640, height=480)
    (bundle_dir / "camera.json").write_text(json.dumps(cam))
    _expect(bundle_dir, "camera.json", "outside the bundle sizes")


def test_a_crash_inside_the_writer_leaves_nothing_a_reader_takes_for_a_bundle(tmp_path, bundle_dir):
    from edge.bundle import bundle_folders

    root = bundle_dir.parent
    half = root / ".cycle_0002.o9tgxlbr.tmp"  # what a kill -9 inside write_bundle leaves
    shutil.copytree(bundle_dir, half)
    (half / "depth.png").unlink()
    assert bundle_folders(root) == [bundle_dir]  # before: the half bundle, sorted first
    write_bundle(make_bundle(), root / "cycle_0002")  # the next write of that name clears its leftover
    assert not half.exists() and [p.name for p in bundle_folders(root)] == ["b", "cycle_0002"]


def test_spec_samples_read(sample_bundles):
    for folder in sample_bundles:
        b = read_bundle(folder)
        assert b.size == (1280, 720) and b.truth is not None and "depth_true" in b.truth


def test_folder_that_is_not_a_bundle(tmp_path):
    with pytest.raises(BundleError) as e:
        read_bundle(tmp_path / "nope")
    assert "not a bundle folder" in str(e.value)


@pytest.mark.parametrize("patch,words", [
    ({"fx": 1e-300}, "no lens's focal length"),  # it would lift every point to NaN
    ({"fy": 1e9}, "no lens's focal length"),
    ({"fx": 10 ** 400}, "'fx' must be a finite number"),  # no float holds it
    ({"width": 10 ** 400}, "outside the bundle sizes"),  # before: OverflowError in the focal check
    ({"distortion": {"model": "rational", "coeffs": [10 ** 400] + [0.0] * 7}}, "8 finite numbers"),
])
def test_numbers_no_camera_has_are_refused(bundle_dir, patch, words):
    test_bad_camera_values(bundle_dir, patch, words)


def test_json_that_python_cannot_hold_is_malformed_not_a_crash(bundle_dir):
    T = np.eye(4).tolist()
    T[0][3] = 10 ** 400
    (bundle_dir / "handeye.json").write_text(json.dumps({"T_base_camera": T}))
    _expect(bundle_dir, "handeye.json", "4x4 array of numbers")
    (bundle_dir / "handeye.json").write_text(json.dumps({"T_base_camera": np.eye(4).tolist()}))
    text = (bundle_dir / "camera.json").read_text()
    (bundle_dir / "camera.json").write_text(text.replace('"fx": 600.0', '"fx": 1' + "0" * 5000))  # past int parsing's limit
    _expect(bundle_dir, "camera.json", "malformed JSON")
    (bundle_dir / "camera.json").write_text(text)
    (bundle_dir / "meta.json").write_text("[" * 100_000 + "]" * 100_000)  # deeper than the parser's stack
    _expect(bundle_dir, "meta.json", "malformed JSON")


@pytest.mark.parametrize("scale", [1e-3, 10.0])  # metres; a slip of the scale
def test_depth_not_in_millimetres_is_refused(bundle_dir, scale):
    depth = cv2.imread(str(bundle_dir / "depth.png"), cv2.IMREAD_UNCHANGED)
    cv2.imwrite(str(bundle_dir / "depth.png"), np.clip(np.round(depth * scale), 1, 65535).astype(np.uint16))
    _expect(bundle_dir, "depth.png", "is it in millimetres")


def test_a_zero_one_mask_is_refused_not_read_as_empty(bundle_dir):
    ribs = cv2.imread(str(bundle_dir / "truth" / "ribs.png"), cv2.IMREAD_UNCHANGED)
    cv2.imwrite(str(bundle_dir / "truth" / "ribs.png"), (ribs > 127).astype(np.uint8))
    _expect(bundle_dir, "truth/ribs.png", "masks are 0 or 255")


def _png(width: int, height: int) -> bytes:
    """A PNG with valid chunks whose header claims width x height (and an IDAT of nothing much)."""
    import struct
    import zlib

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\0" * 64)) + chunk(b"IEND", b"")


@pytest.mark.parametrize("name", ["color.png", "truth/spine.png"])
def test_a_png_header_claiming_a_huge_image_is_refused_before_decoding(bundle_dir, name):
    (bundle_dir / name).write_bytes(_png(100_000, 100_000))  # before: cv2.error (its pixel limit), a traceback
    _expect(bundle_dir, name, "does not match")


def _as_a_plain_user(argv: list[str]) -> list[str]:
    """The cell runs as its own user; root reads any file, so as root the check drops the two capabilities
    that let it (setpriv, util-linux), as the service user would lack them."""
    if os.geteuid() != 0:
        return argv
    setpriv = shutil.which("setpriv")
    assert setpriv, "running as root, the unreadable-file check needs setpriv (util-linux) to drop DAC override"
    caps = "-dac_override,-dac_read_search"
    return [setpriv, f"--inh-caps={caps}", f"--bounding-set={caps}", *argv]


@pytest.mark.parametrize("unreadable", ["camera.json", "color.png", "truth/spine.png", "."])
def test_a_file_or_folder_that_cannot_be_read_is_refused_naming_it(tmp_path, unreadable):
    """`edge plan` on a bundle the service user may not read: exit 2 naming the file (before: a
    PermissionError traceback, exit 1)."""
    import subprocess
    import sys

    from ..conftest import REPO

    b = tmp_path / "b"
    shutil.copytree(REPO / "docs" / "samples" / "sample_1", b)
    (b / unreadable).chmod(0)
    try:
        run = subprocess.run(_as_a_plain_user([sys.executable, "-m", "edge", "plan", str(b), "--masks",
                                               str(b / "truth")]), capture_output=True, text=True, timeout=120)
    finally:
        (b / unreadable).chmod(0o755)
    assert run.returncode == 2, run.stderr[-2000:]
    assert "Traceback" not in run.stderr and "cannot be read" in run.stderr + run.stdout
    named = str(b) if unreadable == "." else unreadable.split("/")[-1]
    assert named in run.stderr + run.stdout


def test_a_missing_folder_and_a_missing_intrinsic_are_named_plainly(tmp_path, sample_bundles):
    with pytest.raises(BundleError) as e:
        read_bundle(tmp_path / "nosuch", prefix=f"{tmp_path / 'nosuch'}/")
    assert str(e.value) == f"{tmp_path / 'nosuch'}: not a bundle folder"  # the path once
    b = tmp_path / "b"
    shutil.copytree(sample_bundles[0], b)
    cam = json.loads((b / "camera.json").read_text())
    del cam["fx"]
    (b / "camera.json").write_text(json.dumps(cam))
    with pytest.raises(BundleError) as e:
        read_bundle(b)
    assert "'fx' is missing" in str(e.value)
