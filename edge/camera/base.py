"""The camera interface the cell codes against, its fault type, and the shared finish.

Every camera (``kinect``, ``replay``, ``synthetic``) is opened once, then
asked for one capture per cycle: ``capture(bundle_dir)`` gathers the frames,
averages the depth, checks the frames are sane, writes the bundle atomically
into ``bundle_dir`` and returns it. Any trouble is a ``CameraError``, but a full
disk (ENOSPC, EDQUOT), which is raised as its ``OSError`` for the cell to call
``disk_low`` (edge/cell/devices.py).

Fault codes (``CameraError.code``):

- ``camera_sdk_missing``: pyk4a or libk4a cannot be imported (kinect)
- ``camera_missing``: no device connected (kinect)
- ``camera_open_failed``: a device is there but would not start (in use, bad mode)
- ``camera_lost``: the device stopped answering or disappeared mid-capture
- ``camera_config_invalid``: an unknown kind, option or mode
- ``camera_not_open``: capture() before open() or after close()
- ``capture_timeout``: a frame did not arrive within ``frame_timeout_ms``
- ``frame_malformed``: the SDK returned a frame of the wrong shape or type
- ``depth_all_invalid``: (nearly) no valid depth after averaging
- ``color_black``: the colour image is black (lens covered, lights off)
- ``color_saturated``: the colour image is blown out
- ``handeye_invalid``: the hand-eye file is missing or unusable
- ``bundle_write_failed``: the bundle could not be written (an I/O error, an existing folder)
- ``replay_empty``: the replay folder holds no bundle
- ``replay_exhausted``: every recorded bundle was served and ``loop`` is off
- ``replay_bundle_invalid``: a recorded bundle fails validation (file named)
"""

from __future__ import annotations

import dataclasses
import json
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from edge.bundle import BundleError, CameraIntrinsics, FrameBundle, parse_handeye, write_bundle
from edge.camera import checks
from edge.camera.averaging import average_depth
from edge.errors import EdgeError
from edge.files import is_disk_full


class CameraError(EdgeError):
    """A camera fault: never plan or cut from this cycle's frames."""


@runtime_checkable
class Camera(Protocol):
    def open(self) -> None: ...

    def capture(self, bundle_dir: Path) -> FrameBundle: ...

    def close(self) -> None: ...

    def info(self) -> dict[str, Any]: ...


class ManagedCamera:
    """`with camera:` opens and closes it (shared by every implementation)."""

    def open(self) -> None:  # pragma: no cover - each camera defines it
        raise NotImplementedError

    def close(self) -> None:  # pragma: no cover
        raise NotImplementedError

    def __enter__(self):
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclasses.dataclass(frozen=True)
class Averaging:
    """How N raw depth frames become depth.png (see averaging.average_depth)."""

    n_frames: int = 10
    min_valid: int = 5
    outlier_mm: float = 25.0
    keep_raw_frames: bool = False
    min_depth_fraction: float = checks.MIN_DEPTH_FRACTION

    def __post_init__(self) -> None:
        if isinstance(self.n_frames, bool) or not isinstance(self.n_frames, int) or not 1 <= self.n_frames <= 99:
            raise CameraError("camera_config_invalid", f"n_frames must be an integer 1..99, got {self.n_frames!r}")
        if isinstance(self.min_valid, bool) or not isinstance(self.min_valid, int) or self.min_valid < 1:
            raise CameraError("camera_config_invalid", f"min_valid must be an integer >= 1, got {self.min_valid!r}")
        if not isinstance(self.outlier_mm, (int, float)) or not 0 <= self.outlier_mm < 10_000:
            raise CameraError("camera_config_invalid", f"outlier_mm must be a number 0..10000, got {self.outlier_mm!r}")
        if not 0 <= self.min_depth_fraction <= 1:
            raise CameraError("camera_config_invalid",
                              f"min_depth_fraction must be 0..1, got {self.min_depth_fraction!r}")


def load_handeye(path: str | Path | None) -> tuple[np.ndarray, str]:
    """T_base_camera from a handeye.json, or the identity (and 'none') when no path is given.

    The Kinect does not know where the robot is; without a hand-eye file the
    bundle says so in meta (``handeye: none``) so nothing downstream mistakes
    the identity for a calibration.
    """
    if path is None or path == "":
        return np.eye(4), "none"
    p = Path(path)
    try:
        obj = json.loads(p.read_text(encoding="utf-8"))
        return parse_handeye(obj, name=str(p)), str(p)
    except FileNotFoundError:
        raise CameraError("handeye_invalid", f"hand-eye file not found: {p}") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CameraError("handeye_invalid", f"cannot read hand-eye file {p}: {exc}") from None
    except BundleError as exc:
        raise CameraError("handeye_invalid", str(exc)) from None


def raise_problem(problem: checks.Problem | None) -> None:
    if problem is not None:
        raise CameraError(*problem)


def utc_now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="milliseconds")


def finish_capture(*, color_bgr: np.ndarray, raw_depth: np.ndarray, camera: CameraIntrinsics,
                   T_base_camera: np.ndarray, meta: dict[str, Any], averaging: Averaging,
                   bundle_dir: Path, truth: dict[str, np.ndarray] | None = None,
                   depth_mm: np.ndarray | None = None) -> FrameBundle:
    """Average, check, write atomically, return the bundle (with ``path`` set).

    ``raw_depth`` is (N, H, W) uint16; ``depth_mm`` may be given instead of
    averaging (replay of a recorded bundle without raw frames).
    """
    size = (camera.width, camera.height)
    raise_problem(checks.color_problem(color_bgr, size))
    meta = dict(meta)
    if depth_mm is None:
        raise_problem(checks.raw_depth_problem(raw_depth, size))
        t0 = time.perf_counter()
        depth_mm = average_depth(raw_depth, averaging.min_valid, averaging.outlier_mm)
        meta["averaging_ms"] = round((time.perf_counter() - t0) * 1e3, 1)
    raise_problem(checks.depth_problem(depth_mm, averaging.min_depth_fraction))
    meta["depth_valid_fraction"] = round(checks.depth_valid_fraction(depth_mm), 4)
    raw = tuple(raw_depth) if (averaging.keep_raw_frames and raw_depth is not None) else ()
    bundle = FrameBundle(color_bgr=color_bgr, depth_mm=depth_mm, camera=camera,
                         T_base_camera=np.asarray(T_base_camera, dtype=np.float64), meta=meta,
                         raw_depth_mm=raw, truth=truth)
    try:
        dest = write_bundle(bundle, bundle_dir)
    except FileExistsError as exc:
        raise CameraError("bundle_write_failed", f"{exc} (captures are never overwritten)") from None
    except (OSError, ValueError) as exc:
        if is_disk_full(exc):  # the disk, not the camera: the cell's disk_low says so
            raise
        raise CameraError("bundle_write_failed", f"cannot write the bundle to {bundle_dir}: {exc}") from None
    return dataclasses.replace(bundle, path=str(dest))
