"""The synthetic camera: renders each capture with the project's generator.

Capture i renders seed ``seed + i`` with ``edge.synth.generate_scene(seed,
size=(w, h), with_depth=True, raw_frames=True, n_frames=n)`` (or an injected
``scene_fn`` of the same signature), averages the raw depth frames like the
Kinect camera does, checks and writes the bundle (truth/ included, so the
simulated cell can plan from the truth masks).

Failures for the cell's fault tests, by capture number (0-based, counted
from open): ``failures="black@2,timeout@5"``, or ``{2: "black"}``, or one
mode for every capture (``failures="saturated"``). Modes:

- ``black`` / ``saturated``: the colour image is zeroed / blown to 255,
  so the frame checks fault with ``color_black`` / ``color_saturated``;
- ``no_depth``: every depth frame is invalid (``depth_all_invalid``);
- ``timeout``: blocks ``timeout_delay_ms`` then ``capture_timeout``;
- ``lost``: ``camera_lost``, and every later capture too (unplugged).

Fault codes: see edge.camera.base.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from edge.bundle import COLOUR_MODES_TEXT, FrameBundle, is_colour_mode
from edge.camera.base import Averaging, CameraError, ManagedCamera, finish_capture, utc_now
from edge.logs import get_logger

log = get_logger(__name__)

FAILURE_MODES = ("black", "saturated", "no_depth", "timeout", "lost")
SceneFn = Callable[..., Any]  # (seed, *, size, with_depth, raw_frames, n_frames) -> FrameBundle-like


def parse_failures(spec: str | Mapping | None) -> tuple[str | None, dict[int, str]]:
    """-> (mode for every capture or None, {capture number: mode})."""
    if spec is None or spec == "" or spec == {}:
        return None, {}
    if isinstance(spec, str) and "@" not in spec and "," not in spec:
        items: list[tuple[Any, Any]] = [("*", spec.strip())]
    elif isinstance(spec, str):
        items = []
        for part in spec.split(","):
            mode, _, at = part.strip().partition("@")
            items.append((at.strip(), mode.strip()))
    elif isinstance(spec, Mapping):
        items = [(k, v) for k, v in spec.items()]
    else:
        raise CameraError("camera_config_invalid", f"failures must be a string or a mapping, got {spec!r}")
    every, at_index = None, {}
    for at, mode in items:
        if mode not in FAILURE_MODES:
            raise CameraError("camera_config_invalid", f"unknown failure mode {mode!r}; one of {FAILURE_MODES}")
        if at == "*":
            every = mode
            continue
        try:
            index = int(at)
        except (TypeError, ValueError):
            raise CameraError("camera_config_invalid", f"failure {mode!r}: capture number {at!r} is not an integer") from None
        if index < 0:
            raise CameraError("camera_config_invalid", f"failure {mode!r}: capture number must be >= 0")
        at_index[index] = mode
    return every, at_index


def _default_scene_fn() -> SceneFn:
    try:
        from edge.synth import generate_scene
    except ImportError as exc:
        raise CameraError("camera_config_invalid", f"the synthetic camera needs edge.synth.generate_scene: {exc}") from None
    return generate_scene


class SyntheticCamera(ManagedCamera):
    """Options: seed (of the first capture), size [w, h], n_frames, min_valid,
    outlier_mm, keep_raw_frames, failures (see above), timeout_delay_ms (how
    long an injected timeout blocks), frame_period_ms (sleep so that a capture
    takes at least n_frames of these, like the device), min_depth_fraction,
    scene_fn (a generator of generate_scene's signature; tests)."""

    def __init__(self, *, seed: int = 0, size: tuple[int, int] | list[int] = (1280, 720), n_frames: int = 10,
                 min_valid: int = 5, outlier_mm: float = 25.0, keep_raw_frames: bool = False,
                 failures: str | Mapping | None = None, timeout_delay_ms: float = 0.0,
                 frame_period_ms: float = 0.0, min_depth_fraction: float | None = None,
                 scene_fn: SceneFn | None = None):
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise CameraError("camera_config_invalid", f"seed must be an integer >= 0, got {seed!r}")
        try:
            w, h = (int(v) for v in size)
        except (TypeError, ValueError):
            raise CameraError("camera_config_invalid", f"size must be [width, height], got {size!r}") from None
        if not is_colour_mode(w, h):
            raise CameraError("camera_config_invalid", f"size {w}x{h} is not one of the Kinect's colour modes "
                              f"{COLOUR_MODES_TEXT}")
        self.seed, self.size = seed, (w, h)
        extra = {} if min_depth_fraction is None else {"min_depth_fraction": min_depth_fraction}
        self.averaging = Averaging(n_frames, min_valid, outlier_mm, keep_raw_frames, **extra)
        self.fail_every, self.fail_at = parse_failures(failures)
        if timeout_delay_ms < 0 or frame_period_ms < 0:
            raise CameraError("camera_config_invalid", "timeout_delay_ms and frame_period_ms must be >= 0")
        self.timeout_delay_ms = float(timeout_delay_ms)
        self.frame_period_ms = float(frame_period_ms)
        self._scene_fn = scene_fn
        self._open = False
        self._lost = False
        self.captures = 0  # capture() calls since open, failed ones included

    def open(self) -> None:
        if self._open:
            return
        if self._scene_fn is None:
            self._scene_fn = _default_scene_fn()
        self._open = True
        self._lost = False
        self.captures = 0
        log.info("camera_opened", kind="synthetic", seed=self.seed, size=list(self.size),
                 n_frames=self.averaging.n_frames)

    def close(self) -> None:
        self._open = False

    def capture(self, bundle_dir: Path) -> FrameBundle:
        if not self._open:
            raise CameraError("camera_not_open", "capture() on a synthetic camera that is not open")
        index = self.captures
        self.captures += 1
        seed = self.seed + index
        mode = self.fail_at.get(index, self.fail_every)
        if mode == "lost" or self._lost:
            self._lost = True
            raise CameraError("camera_lost", f"capture {index}: the (synthetic) camera disappeared")
        if mode == "timeout":
            time.sleep(self.timeout_delay_ms / 1000.0)
            raise CameraError("capture_timeout", f"capture {index}: no frame within {self.timeout_delay_ms:g} ms "
                                                 "(injected)")
        n = self.averaging.n_frames
        t0 = time.perf_counter()
        scene = self._scene_fn(seed, size=self.size, with_depth=True, raw_frames=True, n_frames=n)
        if self.frame_period_ms:
            time.sleep(max(0.0, n * self.frame_period_ms / 1000.0 - (time.perf_counter() - t0)))
        color = np.array(scene.color_bgr, dtype=np.uint8, copy=True)
        raw = np.stack(scene.raw_depth_mm) if len(scene.raw_depth_mm) else None
        depth = None if raw is not None else np.array(scene.depth_mm, dtype=np.uint16, copy=True)
        if mode == "black":
            color[...] = 0
        elif mode == "saturated":
            color[...] = 255
        elif mode == "no_depth":
            if raw is not None:
                raw[...] = 0
            else:
                depth[...] = 0
        meta = dict(getattr(scene, "meta", {}) or {})
        meta.update({"source": "synthetic", "camera": "synthetic", "time": utc_now(), "seed": seed,
                     "capture_index": index, "n_frames": n, "injected_failure": mode,
                     "render_ms": round((time.perf_counter() - t0) * 1e3, 1)})
        bundle = finish_capture(color_bgr=color, raw_depth=raw, camera=scene.camera,
                                T_base_camera=scene.T_base_camera, meta=meta, averaging=self.averaging,
                                bundle_dir=Path(bundle_dir), truth=getattr(scene, "truth", None), depth_mm=depth)
        log.info("camera_capture", kind="synthetic", seed=seed, bundle=bundle.path)
        return bundle

    def info(self) -> dict[str, Any]:
        return {"kind": "synthetic", "serial": None, "temperature_c": None, "open": self._open,
                "mode": {"seed": self.seed, "size": list(self.size), "n_frames": self.averaging.n_frames,
                         "next_seed": self.seed + self.captures, "failures": {
                             "every": self.fail_every, "at": {str(k): v for k, v in sorted(self.fail_at.items())}}}}
