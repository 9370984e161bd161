"""The Azure Kinect (or Orbbec Femto Bolt through its K4A wrapper) via pyk4a 1.5.0.

pyk4a is imported in ``open()`` only: on Linux it needs libk4a even for its
enums, and a cell configured for ``replay`` or ``synthetic`` must not need
the SDK. Depth is registered to the colour camera by the SDK
(``capture.transformed_depth``); ``camera.json`` is the colour camera's
factory calibration (``Calibration.get_camera_matrix`` /
``get_distortion_coefficients``, already in OpenCV's rational order).

The device runs from ``open()`` to ``close()``. Each ``capture()`` first
drops ``discard_frames`` queued captures (the SDK keeps a short queue, so the
first ones may predate the carcass on the table), then takes ``n_frames``
captures, each within ``frame_timeout_ms``. The device's internal
temperature is read from the IMU sample (the only thermometer pyk4a 1.5.0
exposes) and logged with each capture. The 10..25 °C rating is of the air
around the device; inside, a warm unit reads about 25..29 °C at room
temperature (Azure-Kinect-Sensor-SDK issue 1303), so only an internal
reading below 10 °C says for sure that the room is outside it (warned).

Fault codes: see edge.camera.base.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from edge.bundle import MAX_SIZE, CameraIntrinsics, FrameBundle, in_bundle_sizes
from edge.camera.base import Averaging, CameraError, ManagedCamera, finish_capture, load_handeye, utc_now
from edge.logs import get_logger

log = get_logger(__name__)

# colour modes of the device -> (name in pyk4a.ColorResolution, width, height, max fps)
COLOR_MODES = {
    "720p": ("RES_720P", 1280, 720, 30),
    "1080p": ("RES_1080P", 1920, 1080, 30),
    "1440p": ("RES_1440P", 2560, 1440, 30),
    "1536p": ("RES_1536P", 2048, 1536, 30),
    "2160p": ("RES_2160P", 3840, 2160, 30),
    "3072p": ("RES_3072P", 4096, 3072, 15),
}
# depth modes with a depth image -> max fps
DEPTH_MODES = {"NFOV_2X2BINNED": 30, "NFOV_UNBINNED": 30, "WFOV_2X2BINNED": 30, "WFOV_UNBINNED": 15}
FPS_NAMES = {5: "FPS_5", 15: "FPS_15", 30: "FPS_30"}
RATED_AMBIENT_C = (10.0, 25.0)  # the rating is of the air around the device; the reading is internal


def _mode(color_resolution: str, depth_mode: str, fps: int | None) -> tuple[str, int, int, str, int]:
    if color_resolution not in COLOR_MODES:
        raise CameraError("camera_config_invalid", f"color_resolution must be one of {sorted(COLOR_MODES)}, "
                                                   f"got {color_resolution!r}")
    res_name, w, h, color_fps = COLOR_MODES[color_resolution]
    if not in_bundle_sizes(w, h):
        raise CameraError("camera_config_invalid", f"color_resolution {color_resolution} ({w}x{h}) is larger than "
                                                   f"a bundle allows ({MAX_SIZE[0]}x{MAX_SIZE[1]})")
    if depth_mode not in DEPTH_MODES:
        raise CameraError("camera_config_invalid", f"depth_mode must be one of {sorted(DEPTH_MODES)}, got {depth_mode!r}")
    top = min(color_fps, DEPTH_MODES[depth_mode])
    if fps is None:
        fps = top
    if fps not in FPS_NAMES or fps > top:
        raise CameraError("camera_config_invalid", f"fps {fps!r} not possible with {color_resolution} colour and "
                                                   f"{depth_mode} depth (at most {top}; one of 5, 15, 30)")
    return res_name, w, h, depth_mode, fps


class KinectCamera(ManagedCamera):
    """Options: color_resolution (720p 1080p 1440p 1536p 2160p; 3072p is larger
    than a bundle), depth_mode (NFOV_2X2BINNED NFOV_UNBINNED WFOV_2X2BINNED
    WFOV_UNBINNED), fps (default: the fastest the two modes allow), n_frames,
    min_valid, outlier_mm (averaging), frame_timeout_ms (per frame),
    discard_frames (stale queued captures dropped first), keep_raw_frames
    (depth_NN.png in the bundle), handeye_path (handeye.json giving
    T_base_camera; none = identity, marked in meta), device_id,
    min_depth_fraction (below it: depth_all_invalid)."""

    def __init__(self, *, color_resolution: str = "2160p", depth_mode: str = "WFOV_UNBINNED",
                 fps: int | None = None, n_frames: int = 10, min_valid: int = 5, outlier_mm: float = 25.0,
                 frame_timeout_ms: int = 1000, discard_frames: int = 2, keep_raw_frames: bool = False,
                 handeye_path: str | Path | None = None, device_id: int = 0,
                 min_depth_fraction: float | None = None):
        self._res_name, self.width, self.height, self.depth_mode, self.fps = _mode(color_resolution, depth_mode, fps)
        self.color_resolution = color_resolution
        extra = {} if min_depth_fraction is None else {"min_depth_fraction": min_depth_fraction}
        self.averaging = Averaging(n_frames, min_valid, outlier_mm, keep_raw_frames, **extra)
        if not isinstance(frame_timeout_ms, int) or frame_timeout_ms <= 0:
            raise CameraError("camera_config_invalid", f"frame_timeout_ms must be a positive integer, got {frame_timeout_ms!r}")
        if not isinstance(discard_frames, int) or discard_frames < 0:
            raise CameraError("camera_config_invalid", f"discard_frames must be an integer >= 0, got {discard_frames!r}")
        self.frame_timeout_ms = frame_timeout_ms
        self.discard_frames = discard_frames
        self.device_id = device_id
        self.handeye_path = handeye_path
        self._k4a: Any = None
        self._device: Any = None
        self._camera: CameraIntrinsics | None = None
        self._T = np.eye(4)
        self._handeye_source = "none"
        self.serial: str | None = None
        self.temperature_c: float | None = None
        self._lost = False

    # ------------------------------------------------------------ lifecycle

    def open(self) -> None:
        if self._device is not None:
            return
        self._T, self._handeye_source = load_handeye(self.handeye_path)
        try:
            import pyk4a
        except ImportError as exc:  # includes libk4a.so not found
            raise CameraError("camera_sdk_missing",
                              "the Azure Kinect SDK is not available: install libk4a (Azure Kinect Sensor SDK "
                              "1.4, or Orbbec's K4A wrapper for a Femto Bolt) and pyk4a "
                              f"(pip install 'halfsheep-cell[kinect]'); import said: {exc}") from None
        self._k4a = pyk4a
        try:
            count = pyk4a.connected_device_count()
        except pyk4a.K4AException as exc:
            raise CameraError("camera_missing", f"cannot enumerate Kinect devices: {exc!r}") from None
        if count <= self.device_id:
            raise CameraError("camera_missing", f"no Azure Kinect at index {self.device_id} "
                                                f"({count} connected): check the USB-C cable and the power supply")
        config = pyk4a.Config(
            color_resolution=getattr(pyk4a.ColorResolution, self._res_name),
            color_format=pyk4a.ImageFormat.COLOR_BGRA32,
            depth_mode=getattr(pyk4a.DepthMode, self.depth_mode),
            camera_fps=getattr(pyk4a.FPS, FPS_NAMES[self.fps]),
            synchronized_images_only=True,  # every capture holds both colour and depth
        )
        device = pyk4a.PyK4A(config=config, device_id=self.device_id)
        try:
            device.start()
        except pyk4a.K4AException as exc:
            raise CameraError("camera_open_failed", f"the Kinect would not start in {self.color_resolution} / "
                                                    f"{self.depth_mode} @ {self.fps} fps (in use by another "
                                                    f"program?): {exc!r}") from None
        try:
            self.serial = str(device.serial)
            self._camera = self._intrinsics(device.calibration)
        except (pyk4a.K4AException, ValueError) as exc:
            self._stop(device)
            raise CameraError("camera_open_failed", f"cannot read the Kinect's serial or calibration: {exc!r}") from None
        self._device = device
        self._lost = False
        log.info("camera_opened", kind="kinect", serial=self.serial, color=self.color_resolution,
                 depth_mode=self.depth_mode, fps=self.fps, handeye=self._handeye_source)

    def _intrinsics(self, calibration: Any) -> CameraIntrinsics:
        color = self._k4a.CalibrationType.COLOR
        K = np.asarray(calibration.get_camera_matrix(color), dtype=np.float64)
        dist = np.asarray(calibration.get_distortion_coefficients(color), dtype=np.float64).reshape(-1)
        if K.shape != (3, 3) or dist.size != 8 or not (np.all(np.isfinite(K)) and np.all(np.isfinite(dist))):
            raise ValueError(f"unexpected colour calibration: K {K.shape}, {dist.size} distortion coefficients")
        return CameraIntrinsics(self.width, self.height, float(K[0, 0]), float(K[1, 1]), float(K[0, 2]),
                                float(K[1, 2]), tuple(float(d) for d in dist))

    def _stop(self, device: Any) -> None:
        try:
            device.stop()
        except Exception as exc:  # noqa: BLE001 - closing a vanished device must not mask the first fault
            log.warning("camera_stop_failed", error=repr(exc))

    def close(self) -> None:
        self._lost = False
        device, self._device = self._device, None
        if device is not None:
            self._stop(device)
            log.info("camera_closed", kind="kinect", serial=self.serial)

    # ------------------------------------------------------------ capture

    def _get(self, index: int) -> Any:
        k4a = self._k4a
        try:
            return self._device.get_capture(timeout=self.frame_timeout_ms)
        except k4a.K4ATimeoutException:
            raise CameraError("capture_timeout", f"frame {index}: nothing from the Kinect within "
                                                 f"{self.frame_timeout_ms} ms") from None
        except k4a.K4AException as exc:
            # the handle is dead: drop it, so that open() (an operator reset) starts afresh
            device, self._device = self._device, None
            self._lost = True
            self._stop(device)
            raise CameraError("camera_lost", f"frame {index}: the Kinect stopped answering "
                                             f"(unplugged or powered off?): {exc!r}") from None

    def _read_temperature(self) -> float | None:
        try:
            sample = self._device.get_imu_sample(timeout=self.frame_timeout_ms)
            t = float(sample["temperature"])
        except Exception as exc:  # noqa: BLE001 - a missing thermometer reading never stops a capture
            log.debug("camera_temperature_unavailable", error=repr(exc))
            return None
        return round(t, 2) if np.isfinite(t) else None

    def _reopen_lost(self) -> None:
        """Open the Kinect lost at an earlier capture again: a capture after a fault follows the operator's
        reset, and this runs on the vision worker, not the cell's loop. Only the same device: the hand-eye
        calibration belongs to it."""
        was = self.serial
        try:
            self.open()
        except CameraError as exc:
            self._lost = True
            raise CameraError("camera_lost", f"the Kinect was lost and does not open again: {exc.message}") from None
        if was is not None and self.serial != was:
            self.close()
            self._lost = True
            raise CameraError("camera_lost", f"another Kinect is connected (serial {self.serial}, calibrated: {was}): "
                                             "calibrate it (edge calibrate), then restart the cell")

    def capture(self, bundle_dir: Path) -> FrameBundle:
        if self._device is None or self._camera is None:
            if not self._lost:
                raise CameraError("camera_not_open", "capture() on a Kinect camera that is not open")
            self._reopen_lost()
        t0 = time.perf_counter()
        started = utc_now()
        for i in range(self.discard_frames):
            self._get(-1 - i)
        n = self.averaging.n_frames
        raw = np.empty((n, self.height, self.width), np.uint16)
        color = None
        stamps = []
        for i in range(n):
            cap = self._get(i)
            depth = cap.transformed_depth
            if not isinstance(depth, np.ndarray) or depth.shape != (self.height, self.width):
                raise CameraError("frame_malformed", f"frame {i}: registered depth is "
                                                     f"{getattr(depth, 'shape', None)}, expected "
                                                     f"({self.height}, {self.width})")
            raw[i] = depth
            stamps.append(int(cap.depth_timestamp_usec))
            if i == n - 1:  # one colour image is enough; decoding each costs time at 4K
                bgra = cap.color
                if not isinstance(bgra, np.ndarray) or bgra.shape != (self.height, self.width, 4):
                    raise CameraError("frame_malformed", f"colour image is {getattr(bgra, 'shape', None)}, "
                                                         f"expected BGRA ({self.height}, {self.width}, 4)")
                color = np.ascontiguousarray(bgra[:, :, :3])
        frames_ms = (time.perf_counter() - t0) * 1e3
        self.temperature_c = self._read_temperature()
        meta = {
            "source": "kinect", "time": started, "serial": self.serial,
            "color_resolution": self.color_resolution, "depth_mode": self.depth_mode, "fps": self.fps,
            "n_frames": n, "min_valid": self.averaging.min_valid, "outlier_mm": self.averaging.outlier_mm,
            "depth_timestamps_usec": stamps, "frames_ms": round(frames_ms, 1),
            "temperature_c": self.temperature_c, "handeye": self._handeye_source,
        }
        lo, hi = RATED_AMBIENT_C
        if self.temperature_c is not None and self.temperature_c < lo:  # the unit warms itself: the room is colder
            meta["temperature_warning"] = (f"internal {self.temperature_c:g} °C: the room is below the rated "
                                           f"{lo:g}..{hi:g} °C ambient")
            log.warning("camera_temperature", internal_c=self.temperature_c, rated_ambient_c=[lo, hi])
        bundle = finish_capture(color_bgr=color, raw_depth=raw, camera=self._camera, T_base_camera=self._T,
                                meta=meta, averaging=self.averaging, bundle_dir=Path(bundle_dir))
        log.info("camera_capture", kind="kinect", bundle=bundle.path, temperature_c=self.temperature_c,
                 frames_ms=meta["frames_ms"], averaging_ms=bundle.meta.get("averaging_ms"),
                 depth_valid=bundle.meta.get("depth_valid_fraction"))
        return bundle

    def info(self) -> dict[str, Any]:
        return {
            "kind": "kinect", "serial": self.serial, "temperature_c": self.temperature_c, "open": self._device is not None,
            "mode": {"color_resolution": self.color_resolution, "depth_mode": self.depth_mode, "fps": self.fps,
                     "n_frames": self.averaging.n_frames},
            "handeye": self._handeye_source,
        }
