"""The daemon's devices behind small interfaces: camera, segmenter, planner (vision), selected by config.

- camera: ``capture(bundle_dir) -> FrameBundle`` (edge.camera's factory, or the
  simulated cell's camera for ``camera.kind = "sim"``);
- masks: ``masks_for(bundle) -> {'body','ribs','spine'}`` from the ONNX model,
  or from the bundle's truth/ masks (``segmenter.source = "truth"``);
- ``plan(bundle, masks) -> Plan`` (edge.planner).

Everything a device raises reaches the daemon as an ``EdgeError`` with a
stable code: the device's own code when it has one, else ``camera_failed``,
``segment_failed`` or ``plan_failed``.

Fault codes: ``camera_failed``, ``camera_sdk_missing``, ``camera_config_invalid``,
``camera_open_failed``, ``segment_failed``, ``truth_missing``, ``plan_failed``
(plus the camera's, segmenter's and planner's own).
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from edge.bundle import FrameBundle, write_bundle
from edge.config import CameraSection, SegmenterSection, configured_spine_model, expected_model_sha256
from edge.errors import EdgeError
from edge.files import is_disk_full


class Camera(Protocol):
    def capture(self, bundle_dir: str | Path) -> FrameBundle: ...


def open_camera(cfg: CameraSection) -> Camera:
    options: dict[str, Any] = dict(cfg.options)
    try:
        if cfg.kind == "sim":
            from edge.cell.plant_sim import SimCamera
            return SimCamera(**options)
        factory = importlib.import_module("edge.camera.factory")
        return factory.open_camera(cfg.kind, **options)
    except EdgeError as exc:
        if exc.code == "camera_sdk_missing":  # the key that asks for it, for the person who reads exit 78
            raise EdgeError(exc.code, f"{exc.message} (camera.kind = {cfg.kind!r})") from exc
        raise
    except ImportError as exc:  # an install that lacks the camera's SDK
        raise EdgeError("camera_sdk_missing", f"cannot open the {cfg.kind} camera: {exc} (camera.kind = {cfg.kind!r})") from exc
    except (TypeError, ValueError) as exc:  # camera.options that the camera does not take
        raise EdgeError("camera_config_invalid", f"camera.options for {cfg.kind}: {exc}") from exc
    except OSError as exc:
        raise EdgeError("camera_open_failed", f"cannot open the {cfg.kind} camera: {exc}") from exc


def capture(camera: Camera, bundle_dir: Path) -> FrameBundle:
    """One capture, saved atomically as the cycle's bundle folder."""
    try:
        bundle = camera.capture(bundle_dir)
        if not Path(bundle_dir).is_dir():  # a camera that returns frames without writing them
            write_bundle(bundle, bundle_dir)
    except EdgeError:
        raise
    except Exception as exc:  # noqa: BLE001 - any camera trouble is a camera fault, never a crash
        if is_disk_full(exc):  # the disk, not the camera: say so
            raise EdgeError("disk_low", f"the bundle cannot be written: {exc.strerror} ({bundle_dir}): "
                            "free space, then press reset") from exc
        raise EdgeError("camera_failed", f"capture failed: {type(exc).__name__}: {exc}") from exc
    return bundle


class MaskSource:
    def __init__(self, cfg: SegmenterSection):
        self.cfg = cfg
        self._segmenter = None
        self.model: dict | None = None
        if cfg.source == "model":
            try:
                seg = importlib.import_module("edge.segment")
                opts = {"intra_op_threads": cfg.intra_op_threads, "refine_edges": cfg.refine_edges, "flips": cfg.flips,
                        "spine_pass": configured_spine_model(cfg) or seg.SPINE_PASS_SETTINGS[cfg.spine_pass],
                        "min_confidence": {"ribs": cfg.min_rib_confidence, "spine": cfg.min_spine_confidence}}
                if cfg.model_path:
                    # checked again on the bytes loaded: the file may have changed since the config was read
                    self._segmenter = seg.Segmenter(cfg.model_path, expected_sha256=expected_model_sha256(cfg), **opts)
                else:
                    self._segmenter = seg.load_default(**opts)
            except EdgeError:
                raise
            except Exception as exc:  # noqa: BLE001
                raise EdgeError("segment_failed", f"cannot load the segmentation model: {exc}") from exc
            self.model = {"file": str(self._segmenter.path), "sha256": str(self._segmenter.sha256)}
            if self._segmenter.spine_sha256 is not None:  # which strip network drew the spine's ends
                self.model["spine_model"] = {"file": str(self._segmenter.spine_path),
                                             "sha256": str(self._segmenter.spine_sha256)}
            if self._segmenter.spine_end_mm and cfg.use_depth:  # the model's own length for the spine's ends (with depth)
                self.model["spine_end_mm"] = self._segmenter.spine_end_mm

    def masks_for(self, bundle: FrameBundle) -> dict[str, np.ndarray]:
        if self._segmenter is None:
            truth = bundle.truth or {}
            if not all(k in truth for k in ("body", "ribs", "spine")):
                raise EdgeError("truth_missing", f"bundle {bundle.path} has no truth/ masks")
            return {k: truth[k] for k in ("body", "ribs", "spine")}
        try:
            return self._segmenter.segment_bundle(bundle, self.cfg.use_depth)
        except EdgeError:
            raise
        except Exception as exc:  # noqa: BLE001
            raise EdgeError("segment_failed", f"segmentation failed: {exc}") from exc


def plan(bundle: FrameBundle, masks: dict[str, np.ndarray]):
    from edge.planner import plan_bundle
    try:
        return plan_bundle(bundle, masks)
    except EdgeError:
        raise
    except Exception as exc:  # noqa: BLE001
        raise EdgeError("plan_failed", f"planning failed: {type(exc).__name__}: {exc}") from exc
