"""``open_camera(kind, **options)``: the camera named in the config, opened.

Kinds: ``kinect`` (edge.camera.kinect; pyk4a is imported only now, and only
for this kind), ``replay`` (edge.camera.replay), ``synthetic``
(edge.camera.synthetic). An unknown kind or option is ``camera_config_invalid``
with the name in the message; opening faults keep their own codes.
"""

from __future__ import annotations

import importlib
import inspect
from typing import Any

from edge.camera.base import Camera, CameraError

KINDS = {
    "kinect": ("edge.camera.kinect", "KinectCamera"),
    "replay": ("edge.camera.replay", "ReplayCamera"),
    "synthetic": ("edge.camera.synthetic", "SyntheticCamera"),
}


def camera_class(kind: str) -> type:
    if kind not in KINDS:
        raise CameraError("camera_config_invalid", f"unknown camera kind {kind!r}; one of {sorted(KINDS)}")
    module, name = KINDS[kind]
    return getattr(importlib.import_module(module), name)


def make_camera(kind: str, **options: Any) -> Camera:
    """The camera, not yet opened."""
    cls = camera_class(kind)
    params = inspect.signature(cls).parameters
    unknown = sorted(set(options) - set(params))
    if unknown:
        raise CameraError("camera_config_invalid", f"{kind} camera: unknown option(s) {unknown}; "
                                                   f"known: {sorted(params)}")
    missing = sorted(k for k, p in params.items() if p.default is inspect.Parameter.empty and k not in options)
    if missing:
        raise CameraError("camera_config_invalid", f"{kind} camera: option(s) {missing} required")
    return cls(**options)


def open_camera(kind: str, **options: Any) -> Camera:
    camera = make_camera(kind, **options)
    camera.open()
    return camera
