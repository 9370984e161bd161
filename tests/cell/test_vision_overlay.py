"""The cell's per-cycle overlay: drawn from the plan's masks, written for a cycle that could not be planned
too, and a failure to write it logged, never raised into the cycle."""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from edge.bundle import read_bundle
from edge.cell import devices
from edge.cell.motion import MotionError
from edge.cell.vision import VisionWorker
from edge.config import CellConfig, SegmenterSection, with_overrides
from edge.errors import EdgeError
from edge.overlay import draw_plan

from .helpers import wait_for

START_MM = (0.0, 0.0, 150.0)


class Log:
    def __init__(self):
        self.events: list[tuple[str, dict]] = []

    def warning(self, event, **kw):
        self.events.append((event, kw))


def _worker(tmp_path: Path) -> tuple[VisionWorker, Log]:
    cfg = with_overrides(CellConfig(), cell={"state_dir": str(tmp_path)})
    log = Log()
    return VisionWorker(cfg, None, devices.MaskSource(SegmenterSection(source="truth")), log), log


def _overlay_path(worker: VisionWorker, cycle_id: int) -> Path:
    return worker.cfg.bundle_root / f"cycle_{cycle_id:06d}_overlay.png"


def test_a_planned_cycles_overlay_shows_the_regions(tmp_path, samples_dir):
    worker, log = _worker(tmp_path)
    worker.cfg.bundle_root.mkdir(parents=True)
    bundle = read_bundle(samples_dir / "sample_1")
    vision = worker._plan(bundle, 5, None, lambda job: job, START_MM)
    worker.write_overlay(vision.overlay, 5)
    path = _overlay_path(worker, 5)
    wait_for(lambda: path.exists() or log.events, 20, what="the overlay written or its failure logged")
    assert log.events == []
    got = cv2.imread(str(path))
    expected = draw_plan(bundle.color_bgr, vision.plan.pixel, bundle.truth)
    assert np.array_equal(got, expected)
    ribs = bundle.truth["ribs"] != 0
    changed = (got != bundle.color_bgr).any(axis=2)
    assert changed[ribs].mean() > 0.95  # tinted, not only where curves cross them


def test_a_cycle_that_could_not_be_planned_gets_its_overlay_too(tmp_path, samples_dir):
    worker, log = _worker(tmp_path)
    worker.cfg.bundle_root.mkdir(parents=True)
    folder = tmp_path / "b"
    shutil.copytree(samples_dir / "sample_2", folder)
    ribs = cv2.imread(str(folder / "truth" / "ribs.png"), cv2.IMREAD_UNCHANGED)
    cv2.imwrite(str(folder / "truth" / "ribs.png"), np.zeros_like(ribs))
    bundle = read_bundle(folder)
    with pytest.raises(EdgeError) as err:
        worker._plan(bundle, 6, None, lambda job: job, START_MM)
    assert err.value.code == "region_missing"
    worker.write_overlay(err.value.overlay, 6)
    path = _overlay_path(worker, 6)
    wait_for(lambda: path.exists() or log.events, 20, what="the overlay written or its failure logged")
    got = cv2.imread(str(path))
    assert np.array_equal(got, draw_plan(bundle.color_bgr, None, bundle.truth, error="region_missing"))


def test_a_plan_that_motion_refused_is_drawn_with_the_refusal(tmp_path, samples_dir):
    worker, log = _worker(tmp_path)
    bundle = read_bundle(samples_dir / "sample_3")
    with pytest.raises(MotionError) as err:  # no position of the gantry: no first move
        worker._plan(bundle, 7, None, lambda job: job, None)
    what = err.value.overlay
    assert what.pixel is not None and what.error == "motion_unsafe_travel"
    assert np.array_equal(what.masks["ribs"] != 0, bundle.truth["ribs"] != 0)


def test_an_overlay_that_cannot_be_written_is_logged_not_raised(tmp_path, samples_dir):
    from edge.cell.vision import OverlayInputs

    worker, log = _worker(tmp_path)
    worker.cfg.bundle_root.parent.mkdir(parents=True, exist_ok=True)
    worker.cfg.bundle_root.write_text("a file where the bundles' folder should be")
    bundle = read_bundle(samples_dir / "sample_1")
    worker.write_overlay(OverlayInputs(bundle, bundle.truth, None, "region_missing"), 8)
    wait_for(lambda: log.events, 20, what="the failure logged")
    assert [e for e, _ in log.events] == ["overlay_write_failed"]
    assert log.events[0][1]["cycle"] == 8 and "Error" in log.events[0][1]["error"]
