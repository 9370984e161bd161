"""Frame bundles on disk (docs/spec/BUNDLE.md): validated reader, atomic writer.

A bundle is read whole or refused: every file is checked before anything is
returned, and each refusal names the file and what is wrong with it.
"""

from __future__ import annotations

import glob
import json
import math
import os
import shutil
import tempfile
import zlib
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

MIN_SIZE = (1280, 720)  # BUNDLE.md: "1280x720 up to 3840x2160", read as any size in that range
MAX_SIZE = (3840, 2160)
BUNDLE_SIZES_TEXT = f"{MIN_SIZE[0]}x{MIN_SIZE[1]}..{MAX_SIZE[0]}x{MAX_SIZE[1]}"
# The Azure Kinect's colour modes within that range (its 4096x3072 lies beyond it): what is generated
KINECT_COLOUR_MODES = ((1280, 720), (1920, 1080), (2560, 1440), (2048, 1536), (3840, 2160))
COLOUR_MODES_TEXT = ", ".join(f"{w}x{h}" for w, h in KINECT_COLOUR_MODES)
RIGID_TOL = 1e-4  # |R^T R - I| and |det R - 1|; handeye.json is written with 9 decimals
# Focal length in px per image px of width: a lens seeing 170 degrees across (0.044) to 1 degree (57)
FOCAL_PER_WIDTH = (0.04, 60.0)
# The median of a depth image's measurements: the Azure Kinect measures 250..5460 mm (its WFOV and NFOV modes)
DEPTH_RANGE_MM = (200, 6000)
# The spec's sample bundles, copied into the repository beside the spec (docs/spec/../samples, as the spec
# names them) so that a clone stands alone.
SPEC_SAMPLES_DIR = Path(__file__).resolve().parents[1] / "docs" / "samples"


class BundleError(ValueError):
    """A bundle that cannot be used; ``file`` is the offending file's name."""

    def __init__(self, file: str, problem: str):
        super().__init__(f"{file}: {problem}")
        self.file = file
        self.problem = problem


@dataclass(frozen=True)
class CameraIntrinsics:
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    # OpenCV order k1 k2 p1 p2 k3 k4 k5 k6 (rational model); zeros = none
    distortion: tuple[float, ...] = (0.0,) * 8

    @property
    def matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def dist_coeffs(self) -> np.ndarray:
        return np.asarray(self.distortion, dtype=np.float64)

    def to_json(self) -> dict[str, Any]:
        return {
            "width": self.width, "height": self.height,
            "fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy,
            "distortion": {"model": "rational", "coeffs": list(self.distortion)},
        }


@dataclass(frozen=True, eq=False)
class FrameBundle:
    color_bgr: np.ndarray  # (H, W, 3) uint8
    depth_mm: np.ndarray  # (H, W) uint16, 0 = no measurement
    camera: CameraIntrinsics
    T_base_camera: np.ndarray  # (4, 4) float64
    meta: dict[str, Any] = field(default_factory=dict)
    raw_depth_mm: tuple[np.ndarray, ...] = ()
    truth: dict[str, np.ndarray] | None = None  # body/ribs/spine as bool, depth_true as uint16
    path: str | None = None

    @property
    def size(self) -> tuple[int, int]:
        return self.camera.width, self.camera.height


# ---------------------------------------------------------------- reading


def _read_json(folder: Path, name: str) -> Any:
    p = folder / name
    if not p.is_file():
        raise BundleError(name, "missing")
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except (ValueError, RecursionError) as exc:  # bad UTF-8 or JSON, a 5 000-digit number, nesting past the stack
        raise BundleError(name, f"malformed JSON ({type(exc).__name__}: {str(exc)[:200]})") from None


def _finite(v: Any) -> bool:
    """A JSON number that a float holds, finite (an integer of 400 digits is not)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return False
    try:
        return math.isfinite(float(v))
    except OverflowError:
        return False


def _number(name: str, obj: dict, key: str, positive: bool = False) -> float:
    if key not in obj:
        raise BundleError(name, f"'{key}' is missing (a finite number)")
    v = obj[key]
    if not _finite(v):
        raise BundleError(name, f"'{key}' must be a finite number, got {str(v)[:40]!r}")
    if positive and v <= 0:
        raise BundleError(name, f"'{key}' must be positive, got {v!r}")
    return float(v)


def in_bundle_sizes(w: int, h: int) -> bool:
    """Whether a w x h image is of a size a bundle may have (read and written)."""
    return MIN_SIZE[0] <= w <= MAX_SIZE[0] and MIN_SIZE[1] <= h <= MAX_SIZE[1]


def is_colour_mode(w: int, h: int) -> bool:
    """Whether w x h is one of the camera's own colour modes (what the generator and the cameras make)."""
    return (w, h) in KINECT_COLOUR_MODES


def parse_camera(obj: Any, name: str = "camera.json") -> CameraIntrinsics:
    if not isinstance(obj, dict):
        raise BundleError(name, "must be a JSON object")
    w, h = obj.get("width"), obj.get("height")
    for key, v in (("width", w), ("height", h)):
        if isinstance(v, bool) or not isinstance(v, int) or v <= 0:
            raise BundleError(name, f"'{key}' must be a positive integer, got {str(v)[:40]}")
    if not in_bundle_sizes(w, h):  # before any arithmetic on it
        raise BundleError(name, f"size {str(w)[:12]}x{str(h)[:12]} outside the bundle sizes {BUNDLE_SIZES_TEXT}")
    dist = obj.get("distortion", {"model": "rational", "coeffs": [0.0] * 8})
    if not isinstance(dist, dict) or dist.get("model") != "rational":
        raise BundleError(name, "'distortion' must be {\"model\": \"rational\", \"coeffs\": [8 numbers]}")
    coeffs = dist.get("coeffs")
    if (not isinstance(coeffs, list) or len(coeffs) != 8
            or not all(_finite(c) for c in coeffs)):
        raise BundleError(name, f"'distortion.coeffs' must be 8 finite numbers, got {str(coeffs)[:80]}")
    fx, fy = _number(name, obj, "fx", positive=True), _number(name, obj, "fy", positive=True)
    for key, f in (("fx", fx), ("fy", fy)):
        # any lens between 1 and 170 degrees of view across the image: a focal length outside this is a typo
        if not FOCAL_PER_WIDTH[0] * w <= f <= FOCAL_PER_WIDTH[1] * w:
            raise BundleError(name, f"'{key}' = {f:g} px is no lens's focal length for an image {w} px wide "
                                    f"({FOCAL_PER_WIDTH[0]:g}..{FOCAL_PER_WIDTH[1]:g} x the width)")
    cx, cy = _number(name, obj, "cx"), _number(name, obj, "cy")
    for key, c, side in (("cx", cx, w), ("cy", cy, h)):
        if not 0.0 <= c <= side:  # a principal point off the sensor is a typo, not a lens
            raise BundleError(name, f"'{key}' = {c:g} px lies outside the image (0..{side})")
    return CameraIntrinsics(width=w, height=h, fx=fx, fy=fy, cx=cx, cy=cy,
                            distortion=tuple(float(c) for c in coeffs))


def parse_handeye(obj: Any, name: str = "handeye.json") -> np.ndarray:
    if not isinstance(obj, dict) or "T_base_camera" not in obj:
        raise BundleError(name, "must be an object with 'T_base_camera'")
    rows = obj["T_base_camera"]
    if not (isinstance(rows, list) and all(isinstance(r, list) and all(_finite(v) for v in r) for r in rows)):
        raise BundleError(name, "'T_base_camera' must be a 4x4 array of numbers")  # not strings or booleans
    try:
        T = np.array(rows, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise BundleError(name, "'T_base_camera' must be a 4x4 array of numbers") from None
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise BundleError(name, f"'T_base_camera' must be a finite 4x4 array, got shape {T.shape}")
    check_rigid(T, name)
    return T


def check_rigid(T: np.ndarray, name: str = "handeye.json") -> None:
    R = T[:3, :3]
    ortho = float(np.abs(R.T @ R - np.eye(3)).max())
    det = float(np.linalg.det(R))
    if ortho > RIGID_TOL or abs(det - 1.0) > RIGID_TOL:
        raise BundleError(name, f"'T_base_camera' is not a rigid transform (|RᵀR−I|={ortho:.2e}, det={det:.6f})")
    if not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0], atol=1e-9):
        raise BundleError(name, f"'T_base_camera' last row must be 0 0 0 1, got {T[3].tolist()}")


@contextmanager
def _named_under(prefix: str):
    """A BundleError raised inside names its file after ``prefix`` (a folder's path, as the user gave it)."""
    try:
        yield
    except BundleError as exc:
        raise BundleError(prefix + exc.file, exc.problem) from None


@contextmanager
def _readable(root: Path, shown: str):
    """An OSError inside (a file or folder the user may not read, an I/O error) is a BundleError naming the
    file under ``root`` (the folder itself as ``shown``), not a traceback."""
    try:
        yield
    except OSError as exc:
        where = Path(exc.filename) if exc.filename else root
        try:
            name = str(where.relative_to(root))
        except ValueError:  # outside the folder (a link's target): its own path
            name = str(where)
        raise BundleError(shown if name == "." else name, f"cannot be read ({exc.strerror or exc})") from None


PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def png_damage(data: bytes) -> str | None:
    """What is wrong with a PNG file's chunks (lengths, CRCs, IHDR first, IEND last), or None.

    Checked before decoding: libpng prints its own complaint about a broken file straight to stderr, which
    nothing here can silence, ahead of the clear message. Costs a few per cent of the decode (the CRCs).
    """
    if data[:8] != PNG_SIGNATURE:
        return "not a PNG file"
    mv, pos = memoryview(data), 8
    while pos + 12 <= len(data):
        length = int.from_bytes(mv[pos:pos + 4], "big")
        kind = bytes(mv[pos + 4:pos + 8])
        end = pos + 12 + length
        label = kind.decode("ascii", "backslashreplace")
        if end > len(data):
            return f"truncated PNG (ends inside its {label} chunk)"
        if pos == 8 and kind != b"IHDR":
            return f"corrupt PNG (first chunk {label}, not IHDR)"
        if zlib.crc32(mv[pos + 4:end - 4]) != int.from_bytes(mv[end - 4:end], "big"):
            return f"corrupt PNG (CRC error in its {label} chunk)"
        if kind == b"IEND":
            return None
        pos = end
    return "truncated PNG (no IEND chunk)"


def _read_png(folder: Path, name: str, dtype: type, channels: int, size: tuple[int, int] | None) -> np.ndarray:
    p = folder / name
    if not p.is_file():
        raise BundleError(name, "missing")
    data = p.read_bytes()
    damage = png_damage(data)
    if damage:
        raise BundleError(name, damage)
    head = (int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big"))  # IHDR's width, height
    if size is not None and head != size:  # refused before decoding: a header may claim any size
        raise BundleError(name, f"size {head[0]}x{head[1]} does not match {size[0]}x{size[1]}")
    if not (0 < head[0] <= MAX_SIZE[0] and 0 < head[1] <= MAX_SIZE[1]):
        raise BundleError(name, f"size {head[0]}x{head[1]} is larger than any camera mode")
    try:
        img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    except cv2.error:
        img = None
    if img is None:
        raise BundleError(name, "unreadable PNG (corrupt image data)")
    got_ch = 1 if img.ndim == 2 else img.shape[2]
    if img.dtype != dtype:
        bits = {np.uint8: 8, np.uint16: 16}
        raise BundleError(name, f"wrong bit depth: {img.dtype.itemsize * 8}-bit, expected {bits[dtype]}-bit")
    if got_ch != channels:
        raise BundleError(name, f"wrong channel count: {got_ch}, expected {channels}")
    if size is not None and (img.shape[1], img.shape[0]) != size:
        raise BundleError(name, f"size {img.shape[1]}x{img.shape[0]} does not match {size[0]}x{size[1]}")
    return img


def read_bundle(folder: str | os.PathLike, with_truth: bool = True, prefix: str = "") -> FrameBundle:
    """Read and validate a bundle folder; raises BundleError naming the file (after ``prefix``)."""
    root = Path(folder)
    try:
        is_folder = root.is_dir()
    except OSError as exc:  # a folder above it this user may not search
        raise BundleError(str(folder), f"cannot be read ({exc.strerror or exc})") from None
    if not is_folder:  # named as given, once: ``prefix`` is for the files inside
        raise BundleError(str(folder), "not a bundle folder")
    with _named_under(prefix), _readable(root, str(folder)):
        return _read_bundle(root, with_truth, str(folder))


def _read_bundle(root: Path, with_truth: bool, folder: str) -> FrameBundle:
    camera = parse_camera(_read_json(root, "camera.json"))
    size = (camera.width, camera.height)
    T = parse_handeye(_read_json(root, "handeye.json"))
    color = _read_png(root, "color.png", np.uint8, 3, size)
    depth = _read_png(root, "depth.png", np.uint16, 1, size)
    _check_depth_range(depth)
    raw = tuple(_read_png(root, p.name, np.uint16, 1, size) for p in sorted(root.glob("depth_[0-9][0-9].png")))
    meta: dict[str, Any] = {}
    if (root / "meta.json").exists():
        meta = _read_json(root, "meta.json")
        if not isinstance(meta, dict):
            raise BundleError("meta.json", "must be a JSON object")
    truth = None
    if with_truth and (root / "truth").is_dir():
        truth = read_masks(root / "truth", size, prefix="truth/")
        if (root / "truth" / "depth_true.png").exists():
            truth["depth_true"] = _read_png(root / "truth", "depth_true.png", np.uint16, 1, size)
    return FrameBundle(color, depth, camera, T, meta, raw, truth, folder)


def _check_depth_range(depth: np.ndarray) -> None:
    """Millimetres, as BUNDLE.md says: metres or a scale slip would be planned at the wrong height."""
    valid = depth[depth > 0]
    if valid.size == 0:
        return  # no measurement at all: the planner's depth_invalid says so
    median = float(np.median(valid))
    if not DEPTH_RANGE_MM[0] <= median <= DEPTH_RANGE_MM[1]:
        raise BundleError("depth.png", f"median depth {median:.0f} mm is outside any RGB-D camera's range "
                                       f"({DEPTH_RANGE_MM[0]}..{DEPTH_RANGE_MM[1]} mm): is it in millimetres?")


MASK_NAMES = ("body", "ribs", "spine")
MAX_RAW_FRAMES = 100  # depth_NN.png: two digits


def read_masks(folder: str | os.PathLike, size: tuple[int, int] | None = None, prefix: str = "") -> dict[str, np.ndarray]:
    """Read body/ribs/spine masks (8-bit, 0 or 255) as bool arrays."""
    root = Path(folder)
    out = {}
    with _named_under(prefix), _readable(root, str(folder)):
        for name in MASK_NAMES:
            img = _read_png(root, f"{name}.png", np.uint8, 1, size)
            if 0 < int(img.max()) <= 127:
                raise BundleError(f"{name}.png", f"its largest value is {int(img.max())}: masks are 0 or 255 "
                                                 "(a 0/1 mask would read as empty)")
            out[name] = img > 127
    return out


# ---------------------------------------------------------------- writing


def _write_png(path: Path, img: np.ndarray) -> None:
    ok, buf = cv2.imencode(".png", img)
    if not ok:
        raise OSError(f"could not encode {path.name}")
    _write_bytes(path, buf.tobytes())


def _write_bytes(path: Path, data: bytes) -> None:
    with open(path, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def bundle_folders(folder: str | os.PathLike) -> list[Path]:
    """The bundles in a folder (sub-folders holding a color.png), sorted by name; never the hidden
    temp folder a crash left inside ``write_bundle`` (``.<name>.*.tmp``), which is half a bundle."""
    return sorted(p for p in Path(folder).iterdir()
                  if not p.name.startswith(".") and p.is_dir() and (p / "color.png").is_file())


def write_bundle(bundle: FrameBundle, folder: str | os.PathLike) -> Path:
    """Write atomically: a temp folder beside the target, fsync, then rename.

    A crash leaves either no bundle or a whole one, never half of one (what it
    leaves is a hidden temp folder, removed by the next write of the same name
    and skipped by ``bundle_folders``). An existing target is refused rather
    than overwritten (captures are evidence); so is a size ``read_bundle`` refuses.
    """
    dest = Path(folder)
    if dest.exists():
        raise FileExistsError(f"bundle folder already exists: {dest}")
    dest.parent.mkdir(parents=True, exist_ok=True)
    for stale in dest.parent.glob(f".{glob.escape(dest.name)}.*.tmp"):  # a crash's leftover of this bundle
        shutil.rmtree(stale, ignore_errors=True)
    h, w = bundle.depth_mm.shape
    if not in_bundle_sizes(w, h):
        raise ValueError(f"size {w}x{h} outside the bundle sizes {BUNDLE_SIZES_TEXT}: no reader would take "
                         "the bundle")
    if bundle.color_bgr.shape != (h, w, 3) or bundle.color_bgr.dtype != np.uint8:
        raise ValueError("color_bgr must be (H, W, 3) uint8 matching depth")
    if bundle.depth_mm.dtype != np.uint16:
        raise ValueError("depth_mm must be uint16")
    if (bundle.camera.width, bundle.camera.height) != (w, h):
        raise ValueError("camera size does not match the images")
    if len(bundle.raw_depth_mm) > MAX_RAW_FRAMES:
        raise ValueError(f"{len(bundle.raw_depth_mm)} raw depth frames: at most {MAX_RAW_FRAMES} "
                         "(depth_00.png .. depth_99.png) are read back")
    for i, frame in enumerate(bundle.raw_depth_mm):
        if frame.shape != (h, w) or frame.dtype != np.uint16:
            raise ValueError(f"raw depth frame {i} must be ({h}, {w}) uint16 like depth_mm")
    for name, arr in (bundle.truth or {}).items():
        if name not in (*MASK_NAMES, "depth_true"):
            raise ValueError(f"truth {name!r}: no reader reads it (truth is {', '.join(MASK_NAMES)}, depth_true)")
        if np.shape(arr) != (h, w) or (name == "depth_true" and arr.dtype != np.uint16):
            raise ValueError(f"truth {name} must be ({h}, {w}){' uint16' if name == 'depth_true' else ''}")
    tmp = Path(tempfile.mkdtemp(prefix=f".{dest.name}.", suffix=".tmp", dir=dest.parent))
    try:
        _write_png(tmp / "color.png", bundle.color_bgr)
        _write_png(tmp / "depth.png", bundle.depth_mm)
        for i, frame in enumerate(bundle.raw_depth_mm):
            _write_png(tmp / f"depth_{i:02d}.png", frame)
        _write_bytes(tmp / "camera.json", json.dumps(bundle.camera.to_json(), indent=1).encode())
        _write_bytes(tmp / "handeye.json", json.dumps({"T_base_camera": np.asarray(bundle.T_base_camera).tolist()}, indent=1).encode())
        if bundle.meta:
            _write_bytes(tmp / "meta.json", json.dumps(bundle.meta, indent=1, default=str).encode())
        if bundle.truth:
            (tmp / "truth").mkdir()
            for name, arr in bundle.truth.items():
                img = arr if arr.dtype == np.uint16 else (arr.astype(bool).astype(np.uint8) * 255)
                _write_png(tmp / "truth" / f"{name}.png", img)
            _fsync_dir(tmp / "truth")
        _fsync_dir(tmp)
        os.rename(tmp, dest)
        _fsync_dir(dest.parent)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return dest
