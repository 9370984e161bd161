"""`edge plan` end to end as a process: result JSON, overlay, exit codes."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import cv2
import numpy as np
import pytest

from edge.planner import CURVES, KEYPOINTS


def edge(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "edge", *args], capture_output=True, text=True, cwd=cwd, timeout=120)


def test_plan_from_truth_writes_result_and_overlay(sample_bundles, tmp_path):
    folder = sample_bundles[0]
    out, pic = tmp_path / "r.json", tmp_path / "o.png"
    r = edge("plan", str(folder), "--masks", str(folder / "truth"), "--out", str(out), "--overlay", str(pic))
    assert r.returncode == 0, r.stderr
    res = json.loads(out.read_text())
    assert res["ok"] is True and res["bundle"] == str(folder)
    assert set(res["keypoints"]) == set(KEYPOINTS) and set(res["curves"]) == set(CURVES)
    for c in res["curves"].values():
        assert len(c["px"]) == len(c["base_mm"]) > 2
    assert set(res["timing_ms"]) == {"load", "segment", "plan", "lift", "total"}
    expected = json.loads((folder / "expected.json").read_text())
    assert res["orientation"] == expected["orientation"]
    img = cv2.imread(str(pic))
    assert img.shape == (720, 1280, 3)
    assert np.abs(img.astype(int) - cv2.imread(str(folder / "color.png")).astype(int)).sum() > 0


def test_implausible_masks_exit_3_with_a_stable_code(sample_bundles, tmp_path):
    folder = sample_bundles[0]
    masks = tmp_path / "masks"
    shutil.copytree(folder / "truth", masks)
    cv2.imwrite(str(masks / "ribs.png"), np.zeros((720, 1280), np.uint8))
    r = edge("plan", str(folder), "--masks", str(masks), "--overlay", str(tmp_path / "o.png"))
    assert r.returncode == 3
    res = json.loads(r.stdout)
    assert res["ok"] is False and res["error"]["code"] == "region_missing"
    assert "keypoints" not in res and "curves" not in res
    assert (tmp_path / "o.png").exists()


def test_bad_bundle_and_bad_command_line_exit_2(tmp_path):
    r = edge("plan", str(tmp_path / "missing"))
    assert r.returncode == 2 and "not a bundle folder" in r.stderr
    assert edge("plan").returncode == 2
    assert edge("plan", str(tmp_path), "--bogus").returncode == 2


def test_bad_masks_folder_names_the_file(sample_bundles, tmp_path):
    r = edge("plan", str(sample_bundles[0]), "--masks", str(tmp_path))
    assert r.returncode == 2 and "body.png: missing" in r.stderr


def test_a_model_path_with_no_model_file_is_a_bad_command_line(sample_bundles, tmp_path):
    """BUNDLE.md: 2 for a bad command line; a mistyped --model or --spine-model is one, refused before any work."""
    r = edge("plan", str(sample_bundles[0]), "--model", str(tmp_path / "none.onnx"))
    assert r.returncode == 2 and "--model" in r.stderr and "no model file there" in r.stderr and not r.stdout
    r = edge("plan", str(sample_bundles[0]), "--spine-model", str(tmp_path))
    assert r.returncode == 2 and "--spine-model" in r.stderr and "a folder, not a model file" in r.stderr


def test_masks_and_a_model_together_are_refused(sample_bundles, tmp_path):
    from edge.segment.infer import default_model_path
    r = edge("plan", str(sample_bundles[0]), "--masks", str(sample_bundles[0] / "truth"), "--model",
             str(default_model_path()))
    assert r.returncode == 2 and "give one or the other" in r.stderr and not r.stdout


def test_out_and_overlay_into_folders_not_there_yet_are_created(sample_bundles, tmp_path):
    folder = sample_bundles[0]
    out, pic = tmp_path / "results" / "day 1" / "r.json", tmp_path / "pictures" / "a" / "o.png"
    r = edge("plan", str(folder), "--masks", str(folder / "truth"), "--out", str(out), "--overlay", str(pic))
    assert r.returncode == 0, r.stderr
    assert json.loads(out.read_text())["ok"] is True
    assert cv2.imread(str(pic)).shape == (720, 1280, 3)


def test_an_output_that_cannot_be_written_exits_2_naming_it(sample_bundles, tmp_path):
    folder = sample_bundles[0]
    (tmp_path / "a_file").write_text("in the way")
    for flag in ("--out", "--overlay"):
        target = tmp_path / "a_file" / "x"
        r = edge("plan", str(folder), "--masks", str(folder / "truth"), flag, str(target))
        assert r.returncode == 2 and f"{flag} {target}" in r.stderr, r.stderr
        assert "Traceback" not in r.stderr and r.stdout == ""


@pytest.mark.parametrize("overlay", ["a_folder", "r.json"])
def test_an_overlay_that_cannot_be_written_leaves_no_result_behind(sample_bundles, tmp_path, overlay):
    folder = sample_bundles[0]
    (tmp_path / "a_folder").mkdir()
    out = tmp_path / "r.json"
    r = edge("plan", str(folder), "--masks", str(folder / "truth"), "--out", str(out), "--overlay",
             str(tmp_path / overlay))
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert not out.exists() and r.stdout == ""
    r = edge("plan", str(folder), "--masks", str(folder / "truth"), "--overlay", str(tmp_path / "a_folder"))
    assert r.returncode == 2 and r.stdout == ""  # not an ok result on standard output, then a refusal


def test_a_standard_output_that_cannot_take_the_result_exits_2(sample_bundles):
    folder = sample_bundles[0]
    with open("/dev/full", "wb") as full:
        r = subprocess.run([sys.executable, "-m", "edge", "plan", str(folder), "--masks", str(folder / "truth")],
                           stdout=full, stderr=subprocess.PIPE, text=True, timeout=120)
    assert r.returncode == 2 and "cannot write the result to standard output" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr


def test_a_result_not_planned_times_every_stage(sample_bundles, tmp_path):
    folder = sample_bundles[0]
    masks = tmp_path / "masks"
    shutil.copytree(folder / "truth", masks)
    cv2.imwrite(str(masks / "spine.png"), np.zeros((720, 1280), np.uint8))
    r = edge("plan", str(folder), "--masks", str(masks))
    res = json.loads(r.stdout)
    assert r.returncode == 3 and res["error"]["code"] == "region_missing"
    assert set(res["timing_ms"]) == {"load", "segment", "plan", "lift", "total"}
    assert res["timing_ms"]["lift"] == 0.0 and res["timing_ms"]["total"] > 0


def test_a_damaged_colour_or_depth_image_is_named_by_its_path_alone(sample_bundles, tmp_path):
    for name in ("color.png", "depth.png"):
        folder = tmp_path / name.split(".")[0]
        shutil.copytree(sample_bundles[0], folder)
        data = (folder / name).read_bytes()
        (folder / name).write_bytes(data[: len(data) // 2])
        r = edge("plan", str(folder), "--masks", str(folder / "truth"))
        assert r.returncode == 2
        # one clear line, no libpng warning before it
        assert r.stderr.splitlines() == [
            f"edge plan: bad bundle: {folder / name}: truncated PNG (ends inside its IDAT chunk)"]


@pytest.mark.parametrize("suffix", [".txt", ".pgm"])  # .pgm: OpenCV has a writer, for grey pictures only
def test_an_overlay_that_cannot_be_encoded_is_refused_before_anything_is_written(sample_bundles, tmp_path, suffix):
    folder = sample_bundles[0]
    out = tmp_path / "r.json"
    r = edge("plan", str(folder), "--masks", str(folder / "truth"), "--out", str(out), "--overlay",
             str(tmp_path / f"o{suffix}"))
    assert r.returncode == 2 and f"cannot write an overlay as {suffix}" in r.stderr and "Traceback" not in r.stderr
    assert "[ERROR" not in r.stderr and not out.exists()


def test_out_over_an_existing_file_keeps_its_mode(sample_bundles, tmp_path):
    import os
    import stat

    folder = sample_bundles[0]
    out = tmp_path / "r.json"
    out.write_text("old")
    os.chmod(out, 0o644)
    assert edge("plan", str(folder), "--masks", str(folder / "truth"), "--out", str(out)).returncode == 0
    assert stat.S_IMODE(out.stat().st_mode) == 0o644 and json.loads(out.read_text())["ok"]
