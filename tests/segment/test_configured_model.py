"""A configured model (`[segmenter] model_path`) is checked by hash, the key or its sidecar, like the shipped one."""

from __future__ import annotations

import shutil

import numpy as np

import pytest

from edge.cell.devices import MaskSource
from edge.config import ConfigError, config_from_dict
from edge.segment import SegmentError, default_model_path
from edge.segment.model_file import read_sidecar, sidecar_path, write_sidecar
from edge.segment.shipped import MODEL_SHA256, SPINE_SHA256


@pytest.fixture
def site_model(tmp_path):
    """A copy of the shipped model elsewhere, with its sidecar, as `edge finetune` leaves one."""
    model = tmp_path / "site" / "model.onnx"
    model.parent.mkdir()
    shutil.copyfile(default_model_path(), model)
    assert write_sidecar(model) == MODEL_SHA256
    return model


def refused(seg: dict) -> ConfigError:
    with pytest.raises(ConfigError) as e:
        config_from_dict({"segmenter": seg})
    assert e.value.code == "config_invalid"
    return e.value


def test_sidecar_round_trip_in_sha256sum_format(site_model):
    assert sidecar_path(site_model).read_text() == f"{MODEL_SHA256}  model.onnx\n"
    assert read_sidecar(site_model) == MODEL_SHA256


def test_a_model_with_its_sidecar_is_accepted_and_loaded_checked(site_model):
    cfg = config_from_dict({"segmenter": {"model_path": str(site_model)}})
    src = MaskSource(cfg.segmenter)
    assert {k: src.model[k] for k in ("file", "sha256")} == {"file": str(site_model), "sha256": MODEL_SHA256}
    # the shipped weights under another name: the shipped strip network, recorded with the plan
    assert src.model["spine_model"]["sha256"] == SPINE_SHA256


@pytest.fixture
def site_strip(site_model):
    """The spine pass's strip network beside the site model, with its sidecar, as `edge finetune` writes it."""
    strip = site_model.parent / "spine_strip.onnx"
    shutil.copyfile(default_model_path().parent / "spine_strip.onnx", strip)
    assert write_sidecar(strip) == SPINE_SHA256
    return strip


def test_a_configured_strip_network_is_hash_checked_and_runs_the_spine_pass(site_strip):
    cfg = config_from_dict({"segmenter": {"spine_model_path": str(site_strip)}})
    src = MaskSource(cfg.segmenter)
    assert src.model["spine_model"] == {"file": str(site_strip), "sha256": SPINE_SHA256}
    data = bytearray(site_strip.read_bytes())
    data[len(data) // 2] ^= 0x01
    site_strip.write_bytes(bytes(data))
    assert refused({"spine_model_path": str(site_strip)}).message.startswith("segmenter.spine_model_path")


def test_a_strip_network_without_its_hash_or_with_the_pass_off_is_refused(site_strip):
    e = refused({"spine_model_path": str(site_strip), "spine_pass": "off"})
    assert e.message.startswith("segmenter.spine_model_path") and "off" in e.message
    sidecar_path(site_strip).unlink()
    e = refused({"spine_model_path": str(site_strip)})
    assert e.message.startswith("segmenter.spine_model_path") and "spine_strip.onnx.sha256" in e.message
    assert refused({"spine_model_path": str(site_strip.parent / "absent.onnx")}).message.startswith(
        "segmenter.spine_model_path")


def test_an_explicit_hash_is_accepted_without_a_sidecar(site_model):
    sidecar_path(site_model).unlink()
    cfg = config_from_dict({"segmenter": {"model_path": str(site_model), "expected_sha256": MODEL_SHA256.upper()}})
    assert MaskSource(cfg.segmenter).model["sha256"] == MODEL_SHA256


def test_a_model_without_any_hash_is_refused_naming_the_key(site_model):
    sidecar_path(site_model).unlink()
    e = refused({"model_path": str(site_model)})
    assert e.message.startswith("segmenter.model_path") and "model.onnx.sha256" in e.message


def test_a_sidecar_that_is_not_a_hash_is_refused(site_model):
    sidecar_path(site_model).write_text("not a hash  model.onnx\n")
    assert refused({"model_path": str(site_model)}).message.startswith("segmenter.model_path")


def test_a_changed_model_is_refused_against_its_sidecar(site_model):
    data = bytearray(site_model.read_bytes())
    data[len(data) // 2] ^= 0x01
    site_model.write_bytes(bytes(data))
    e = refused({"model_path": str(site_model)})
    assert e.message.startswith("segmenter.model_path") and MODEL_SHA256 in e.message


def test_a_mismatching_explicit_hash_is_refused_naming_it(site_model):
    e = refused({"model_path": str(site_model), "expected_sha256": "0" * 64})
    assert e.message.startswith("segmenter.expected_sha256")
    assert refused({"model_path": str(site_model), "expected_sha256": "abc"}).message.startswith("segmenter.expected_sha256")


def test_a_missing_model_file_and_a_stray_hash_are_refused(tmp_path):
    assert refused({"model_path": str(tmp_path / "absent.onnx")}).message.startswith("segmenter.model_path")
    assert refused({"expected_sha256": MODEL_SHA256}).message.startswith("segmenter.expected_sha256")


def test_the_truth_source_does_not_need_the_model(tmp_path):
    config_from_dict({"segmenter": {"source": "truth", "model_path": str(tmp_path / "absent.onnx")}})


def test_a_model_swapped_after_the_config_was_read_is_refused_at_load(site_model):
    cfg = config_from_dict({"segmenter": {"model_path": str(site_model)}})
    site_model.write_bytes(site_model.read_bytes()[:-10])
    with pytest.raises(SegmentError) as e:
        MaskSource(cfg.segmenter)
    assert e.value.code == "model_hash_mismatch"


def test_the_shipped_site_example_runs_in_the_cell_as_its_card_says(sample_bundles):
    """models/site_example: both networks match their sidecars and the run's record, and the cell segments
    with them through model_path and spine_model_path (its own strip network, not the shipped one)."""
    import json

    from tests.conftest import REPO

    folder = REPO / "models" / "site_example"
    record = json.loads((folder / "finetune.json").read_text())
    model, strip = folder / record["model"]["file"], folder / record["spine_model"]["file"]
    assert read_sidecar(model) == record["model"]["sha256"] and read_sidecar(strip) == record["spine_model"]["sha256"]
    assert record["spine_model"]["sha256"] != SPINE_SHA256
    card = (folder / "card.md").read_text()
    assert record["model"]["sha256"] in card and record["spine_model"]["sha256"] in card
    cfg = config_from_dict({"segmenter": {"model_path": str(model), "spine_model_path": str(strip)}})
    src = MaskSource(cfg.segmenter)
    assert src.model["sha256"] == record["model"]["sha256"]
    assert src.model["spine_model"]["sha256"] == record["spine_model"]["sha256"]
    # the length the run chose for the spine's ends is in the model file, and the cell takes it from there
    assert src.model["spine_end_mm"] == record["spine_ends"]["mm"] > 0
    assert f"| spine ends | {record['spine_ends']['mm']:g} mm:" in card
    from edge.bundle import read_bundle

    masks = src.masks_for(read_bundle(sample_bundles[0]))  # a sample of its plant, which it never saw
    assert masks["body"].any() and masks["ribs"].any() and masks["spine"].any()


@pytest.mark.parametrize("key", ["model_path", "spine_model_path"])
def test_a_mistyped_model_path_is_named_as_no_model_not_as_a_missing_hash(tmp_path, key):
    for wrong in (tmp_path / "modle.onnx", tmp_path):  # a typo, or the run's folder instead of its file
        e = refused({key: str(wrong)})
        assert f"segmenter.{key}" in e.message and "sha256" not in e.message.lower(), e.message


def test_edge_plan_with_a_site_model_and_its_strip_network_plans_what_the_cell_plans(sample_bundles, tmp_path, capsys):
    """`edge plan --model M --spine-model S`, the check before shipping, segments as the cell with model_path M and
    spine_model_path S does, each file checked against its .sha256 as the cell checks them."""
    from edge.bundle import read_bundle
    from edge.cli import main
    from edge.plan_cmd import plan_once
    from tests.conftest import REPO

    folder = REPO / "models" / "site_example"
    model, strip = folder / "model.onnx", folder / "spine_strip.onnx"
    result, _, masks, _ = plan_once(str(sample_bundles[0]), None, str(model), str(strip))
    cfg = config_from_dict({"segmenter": {"model_path": str(model), "spine_model_path": str(strip)}})
    src = MaskSource(cfg.segmenter)
    cell = src.masks_for(read_bundle(sample_bundles[0]))
    assert all(np.array_equal(masks[k], cell[k]) for k in ("body", "ribs", "spine"))
    assert result["model"]["spine_model"] == src.model["spine_model"] and result["model"]["spine_end_mm"] > 0
    # a model whose .sha256 says otherwise, or a strip network without one, is refused as the cell refuses them
    bad = tmp_path / "m"
    bad.mkdir()
    shutil.copyfile(model, bad / "model.onnx")
    (bad / "model.onnx.sha256").write_text("0" * 64 + "  model.onnx\n")
    shutil.copyfile(strip, bad / "strip.onnx")
    assert plan_once(str(sample_bundles[0]), None, str(bad / "model.onnx"))[0]["error"]["code"] == "model_hash_mismatch"
    assert plan_once(str(sample_bundles[0]), None, str(model), str(bad / "strip.onnx"))[0]["error"]["code"] == \
        "model_hash_missing"
    assert main(["plan", str(sample_bundles[0]), "--masks", str(sample_bundles[0] / "truth"), "--spine-model",
                 str(strip)]) == 2
    assert "no model runs" in capsys.readouterr().err
