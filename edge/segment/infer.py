"""Segmenter: onnxruntime CPU session over the shipped model, two passes (see preprocess)."""

from __future__ import annotations

import ctypes
import functools
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from edge.bundle import CameraIntrinsics, FrameBundle
from edge.segment import height, refine, spine_ends, spine_strip
from edge.segment.spine_pass import merge as merge_strip
from edge.segment.spine_pass import strip_lead, strip_of_labels
from edge.segment import preprocess as pp
from edge.segment.errors import SegmentError
from edge.segment.model_file import read_verified

MIN_IMAGE_SIDE_PX, MAX_IMAGE_SIDE_PX = 64, 4096
NUM_CLASSES = 4


def _shipped() -> tuple[str, str]:
    try:
        from edge.segment.shipped import MODEL_FILE, MODEL_SHA256
    except ImportError:
        raise SegmentError("model_missing", "no model is recorded in this build (edge/segment/shipped.py)") from None
    return MODEL_FILE, MODEL_SHA256


def default_model_path() -> Path:
    """models/<the shipped file> in the checkout (or the installed tree)."""
    return Path(__file__).resolve().parents[2] / "models" / _shipped()[0]


def _shipped_spine() -> tuple[Path, str]:
    try:
        from edge.segment.shipped import SPINE_FILE, SPINE_SHA256
    except ImportError:
        raise SegmentError("model_missing", "no spine-pass model is recorded in this build (edge/segment/shipped.py)") from None
    return Path(__file__).resolve().parents[2] / "models" / SPINE_FILE, SPINE_SHA256


def load_default(**options) -> "Segmenter":
    """The shipped model, refused unless its SHA-256 is the recorded one; ``options`` as Segmenter's."""
    return Segmenter(default_model_path(), expected_sha256=_shipped()[1], **options)


# glibc's malloc hands blocks from 128 KiB up back to the kernel when they are
# freed and maps them afresh on the next call: 1,600 page faults a call at
# 1280x720 (5,500 at 3840x2160), about 8 of a call's 51 ms of CPU at 1280x720
# on the development VM. Every per-call array (the largest, a 3840x2160
# frame's labels, 8 MiB) is below this threshold, so after the first call
# they come from memory the process keeps.
_MALLOC_MMAP_THRESHOLD_BYTES = 32 << 20  # glibc's largest allowed value
_MALLOC_TRIM_THRESHOLD_BYTES = 256 << 20
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3  # mallopt's parameter numbers (malloc.h)


@functools.cache  # a setting of the process: once is enough, whatever the number of Segmenters
def keep_freed_memory() -> bool:
    """Make glibc keep freed blocks for reuse (process-wide); False where there is no glibc mallopt."""
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    return bool(mallopt(_M_MMAP_THRESHOLD, _MALLOC_MMAP_THRESHOLD_BYTES)) and bool(
        mallopt(_M_TRIM_THRESHOLD, _MALLOC_TRIM_THRESHOLD_BYTES))


def _session(data: bytes, path: Path, intra_op_threads: int):
    import onnxruntime as ort

    so = ort.SessionOptions()
    # The highest level was ~30 % faster here; the optimised graph is built at
    # load and never saved (it is specific to the machine that makes it).
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    so.intra_op_num_threads = intra_op_threads
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.log_severity_level = 3
    # The pool's threads busy-wait between the operators of a run (no wake-up
    # per operator) and stop when the run ends: left spinning after a run they
    # took the cores from the post-processing and the interlock loop (a
    # 1280x720 frame 86-94 ms against 69-70, twice the CPU); never spinning, a
    # frame was 1.2-1.7 ms slower at the same CPU (paired runs, bench machine).
    so.add_session_config_entry("session.intra_op.allow_spinning", "1")
    so.add_session_config_entry("session.force_spinning_stop", "1")
    try:
        return ort.InferenceSession(data, sess_options=so, providers=["CPUExecutionProvider"])
    except Exception as exc:  # onnxruntime raises several private exception types
        raise SegmentError("model_invalid", f"{path} is not a loadable ONNX model: {exc}") from None


# Below these mean probabilities (preprocess.region_confidence) the masks are
# refused (segmentation_unsure). Measured for the shipped model (the mirrored
# pass and the spine pass on; its card has the history): on 200 held-out scenes of the
# project's generator (1.10; 1.9 and 1.8 the same to 0.003) the lowest were
# ribs 0.970, spine 0.933; on the other generator's three samples ribs >= 0.989,
# spine >= 0.957; a red ellipse without bones (tests/segment/test_quality.py), whose
# masks the planner's area checks let through with an earlier model, gives
# ribs 0.923 and spine 0.655 (refused on both). The cell's defaults ([segmenter] in edge/config.py) are these numbers
# (tests/segment/test_gate.py).
MIN_CONFIDENCE = {"ribs": 0.95, "spine": 0.88}
# The extra passes of flip averaging: axes of the (1, 3, H, W) input mirrored in
# each. The logits come at half the input's size, so mirroring them back is exact.
FLIP_AXES = {1: (), 2: ((3,),), 4: ((3,), (2,), (2, 3))}
# One mirrored pass: on the samples of a generator never trained on spine 79.5 -> 81.4 %,
# ribs 95.0 -> 95.6 %, curves 27 -> 47 %; on 200 own scenes every figure up a little
# (models/README.md); 6-8 ms at 1280x720. The cell's default too ([segmenter] flips).
DEFAULT_FLIPS = 2
DEFAULT_SPINE_PASS = None  # auto: with the shipped segment model (Segmenter's spine_pass)
SPINE_PASS_SETTINGS = {"auto": None, "on": True, "off": False}  # [segmenter] spine_pass, --spine-pass -> Segmenter's


def unsure_classes(confidence: dict[str, float], minimum: dict[str, float]) -> dict[str, float]:
    """The classes below their threshold, with their confidence. A class that won no
    pixel (0) is left out: the planner's region_missing says more about it."""
    return {k: round(confidence[k], 3) for k, v in minimum.items() if 0.0 < confidence[k] < v}


class Segmenter:
    """Colour image in, full-resolution bool masks 'body', 'ribs', 'spine' out.

    ``min_confidence``: per class ('ribs', 'spine'), the least mean probability
    that ``segment`` accepts; below it SegmentError('segmentation_unsure') and
    nothing is planned. None: MIN_CONFIDENCE; {}: no gate (evaluation).
    ``refine_edges``: the boundaries follow the colour image's edges
    (edge.segment.refine); False gives the network's own, resized.
    ``flips``: 1, or 2 / 4 to average the segment pass's logits over the window
    of the crop where the ribs and spine are, mirrored in u / in u, v and both
    (the planner does not care which way the carcass lies; each flip costs one
    more pass of the network on that window).
    ``spine_pass``: True: the shipped strip network (models/, hash-checked) looks
    again at the spine band the segment pass found (edge.segment.spine_pass);
    (path, sha256 or None): that strip network instead (evaluation); False: none;
    None (auto): True with the shipped segment model, False with any other (a
    model adapted by ``edge finetune`` has learnt its plant's spine, and the
    generic strip network lost it 2.3 points of spine IoU on that plant).
    ``spine_end_mm``: how far the spine's two ends are carried on along its axis
    (edge.segment.spine_ends, with depth only); None: what the model file
    records (``edge finetune`` measures it on the plant's captures), else 0.
    """

    def __init__(self, model_path: str | Path, *, expected_sha256: str | None = None, intra_op_threads: int = 2,
                 min_confidence: dict[str, float] | None = None, refine_edges: bool = True, flips: int = DEFAULT_FLIPS,
                 spine_pass: bool | tuple[str | Path, str | None] | None = None, spine_end_mm: float | None = None):
        if not isinstance(intra_op_threads, int) or intra_op_threads < 1:
            raise ValueError(f"intra_op_threads must be a positive int, got {intra_op_threads!r}")
        self.min_confidence = dict(MIN_CONFIDENCE if min_confidence is None else min_confidence)
        unknown = set(self.min_confidence) - {"carcass", "ribs", "spine"}
        if unknown or not all(0.0 <= v <= 1.0 for v in self.min_confidence.values()):
            raise ValueError(f"min_confidence must map carcass/ribs/spine to 0..1, got {min_confidence!r}")
        self.last_confidence: dict[str, float] | None = None
        self.last_table: height.TablePlane | None = None  # the table the last depth fusion used, None without
        self.refine_edges = bool(refine_edges)
        if flips not in FLIP_AXES:
            raise ValueError(f"flips must be one of {sorted(FLIP_AXES)}, got {flips!r}")
        self.flips = flips
        self.path = Path(model_path)
        keep_freed_memory()
        data, self.sha256 = read_verified(self.path, expected_sha256)
        self._sess = _session(data, self.path, intra_op_threads)
        inputs, outputs = self._sess.get_inputs(), self._sess.get_outputs()
        _check_input(self.path, inputs, outputs)
        self._input = inputs[0].name
        self.intra_op_threads = intra_op_threads
        # the table's fit, the lower halves of the frame's shrinks, the confidence and part of the
        # edge refinement run here, beside the main thread
        self._beside = ThreadPoolExecutor(max_workers=1, thread_name_prefix="segment-beside")
        self._check_output()
        self.spine_end_mm = self._model_spine_end_mm(data) if spine_end_mm is None else spine_end_mm
        spine_ends.check_mm(self.spine_end_mm, "spine_end_mm")
        self.spine_path = self.spine_sha256 = self._spine = None
        if not (spine_pass is None or isinstance(spine_pass, bool) or
                (isinstance(spine_pass, tuple) and len(spine_pass) == 2)):
            raise ValueError(f"spine_pass must be None, a bool or (path, sha256), got {spine_pass!r}")
        if spine_pass is None:  # auto: the strip network belongs to the shipped segment model
            spine_pass = self.sha256 == _shipped()[1]
        if spine_pass:
            self.spine_path, want = _shipped_spine() if spine_pass is True else (Path(spine_pass[0]), spine_pass[1])
            spine_data, self.spine_sha256 = read_verified(self.spine_path, want)
            self._spine = _session(spine_data, self.spine_path, intra_op_threads)
            _check_input(self.spine_path, self._spine.get_inputs(), self._spine.get_outputs())
            self._spine_input = self._spine.get_inputs()[0].name
            _check_probe(self.spine_path, self._run_spine, (1, 3, spine_strip.STRIP_HEIGHT_PX, 64), 2)

    def _model_spine_end_mm(self, data: bytes) -> float:
        """The spine end extension the model file records (its metadata), 0 when it records none."""
        text = self._sess.get_modelmeta().custom_metadata_map.get(spine_ends.METADATA_KEY)
        if text is None:
            return 0.0
        if data.count(spine_ends.METADATA_KEY.encode()) > 1:  # onnxruntime keeps one of them, silently
            raise SegmentError("model_invalid", f"{self.path} records {spine_ends.METADATA_KEY} more than once")
        try:
            return spine_ends.parse_mm(text, f"{self.path} ({spine_ends.METADATA_KEY})")
        except ValueError as exc:
            raise SegmentError("model_invalid", str(exc)) from None

    def _check_output(self) -> None:
        _check_probe(self.path, self._run, (1, 3, 64, 64), NUM_CLASSES)

    def _run(self, x: np.ndarray) -> np.ndarray:
        try:
            return self._sess.run(None, {self._input: x})[0]
        except Exception as exc:
            raise SegmentError("inference_failed", f"onnxruntime failed: {exc}") from None

    def _run_spine(self, x: np.ndarray) -> np.ndarray:
        try:
            return self._spine.run(None, {self._spine_input: x})[0]
        except Exception as exc:
            raise SegmentError("inference_failed", f"onnxruntime failed on the spine pass: {exc}") from None

    def _segment_pass(self, x: np.ndarray) -> np.ndarray:
        """(4, h, w) logits of the crop; with flips, averaged over the mirror images of the
        window where the first pass found ribs or spine (pp.flip_window), mirrored back first."""
        logits = self._run(x)[0]
        window = pp.flip_window(refine.argmax_labels(logits)) if self.flips > 1 else None
        if window is None:
            return logits
        y0, y1, x0, x1 = window
        sub = x[:, :, 2 * y0 : 2 * y1, 2 * x0 : 2 * x1]  # logit cells are 2x2 input pixels
        mirrored = np.zeros((logits.shape[0], y1 - y0, x1 - x0), np.float32)
        for axes in FLIP_AXES[self.flips]:
            mirrored += np.flip(self._run(np.ascontiguousarray(np.flip(sub, axes)))[0], tuple(a - 1 for a in axes))
        # inside: the mean of all passes; towards a window edge inside the crop, where the
        # mirrored passes lacked the context beyond it, back to the first pass alone
        own = logits[:, y0:y1, x0:x1]
        mean = (own + mirrored) * np.float32(1.0 / self.flips)
        w = pp.window_weights(window, logits.shape[1:])
        own += w * (mean - own)
        return logits

    def labels(self, color_bgr: np.ndarray, depth_mm: np.ndarray | None = None,
               camera: CameraIntrinsics | None = None) -> np.ndarray:
        """Per-pixel class labels (0 background, 1 carcass, 2 ribs, 3 spine) at full resolution.

        With ``depth_mm`` (registered to the colour image, 0 = no measurement)
        and the colour ``camera``, the body is the carcass's height above the
        table (edge.segment.height); without them, the network's alone.
        ``last_confidence`` and ``last_table`` are then this call's (for tools calling
        from one thread; ``segment`` gates on its own call's, whatever other threads do).
        """
        labels, self.last_confidence, self.last_table = self._labels(color_bgr, depth_mm, camera)
        return labels

    def _labels(self, color_bgr, depth_mm, camera):
        """(labels, confidence or None, the table plane or None) of one call: nothing kept on self."""
        img = _check_image(color_bgr)
        _check_depth(depth_mm, camera, img.shape[:2])
        H, W = img.shape[:2]
        lw, lh = pp.locate_size(W, H)
        x_locate = pp.to_input(pp.resize(img, (lw, lh), self._beside))
        # the table's fit needs only the depth: it runs while the network does (numpy and
        # onnxruntime both release the GIL)
        table = self._beside.submit(height.fit_table, depth_mm, camera) if depth_mm is not None else None
        coarse = self._run(x_locate)[0]
        body_low = np.argmax(coarse, axis=0) != pp.LABEL_BACKGROUND
        found = pp.box_of_mask(body_low, W / body_low.shape[1], H / body_low.shape[0])
        if found is None:
            plane = table.result() if table is not None else None
            return np.zeros((H, W), np.uint8), None, plane  # no carcass: the planner reports region_missing
        box = pp.crop_box(*found)
        logits = self._segment_pass(pp.to_input(pp.extract(img, box, beside=self._beside)))
        winners = refine.argmax_and_max(logits)  # the confidence's and the spine pass's
        confidence = self._beside.submit(pp.region_confidence, logits, winners)  # read only: beside the rest
        plane = None
        try:
            if table is not None:
                plane = table.result()  # None: no table in view, the network alone
            strip = strip_of_labels(winners[0], box) if self._spine is not None else None
            verdict = strip_lead(self._run_spine, img, strip) if strip is not None else None
        finally:  # waited for even when the spine pass raised: no work left running
            conf = confidence.result()

        def adjust(leads, x0, y0, step):
            if strip is not None:  # before the height: that has the last word on body or not
                merge_strip(leads, strip, verdict, x0, y0, step)
            if plane is not None:
                height.fuse_on_grid(leads, depth_mm, camera, plane, x0, y0, step)
        labels = pp.labels_from_logits(logits, box, (W, H), img if self.refine_edges else None, adjust, self._beside)
        return spine_ends.extend_spine_ends(labels, self.spine_end_mm, depth_mm, camera), conf, plane

    def segment(self, color_bgr: np.ndarray, depth_mm: np.ndarray | None = None,
                camera: CameraIntrinsics | None = None) -> dict[str, np.ndarray]:
        """The masks, or SegmentError('segmentation_unsure') when the model is unsure of them.
        Depth and camera as in ``labels``; the gate reads this call's confidence."""
        labels, conf, self.last_table = self._labels(color_bgr, depth_mm, camera)
        self.last_confidence = conf
        masks = pp.masks_from_labels(labels)
        if conf is not None:
            low = unsure_classes(conf, self.min_confidence)
            if low:
                raise SegmentError("segmentation_unsure", f"the model is unsure of {', '.join(low)}: mean "
                                   f"probability {low} below {self.min_confidence}; nothing is planned from these masks")
        return masks

    def segment_bundle(self, bundle: FrameBundle, use_depth: bool = True) -> dict[str, np.ndarray]:
        """``segment`` on a bundle's colour image, with its depth and camera unless ``use_depth`` is False."""
        if not use_depth:
            return self.segment(bundle.color_bgr)
        return self.segment(bundle.color_bgr, bundle.depth_mm, bundle.camera)


def _check_input(path: Path, inputs, outputs) -> None:
    """One float input of 3 channels whose height and width are free (any frame's crop), one output."""
    shape = inputs[0].shape if len(inputs) == 1 else ()
    if (len(inputs) != 1 or len(outputs) != 1 or len(shape) != 4 or inputs[0].type != "tensor(float)"
            or shape[1] != 3 or isinstance(shape[2], int) or isinstance(shape[3], int)):
        raise SegmentError("model_invalid", f"{path}: expected one float input (n, 3, h, w) of any h and w, and one "
                                            f"output; it has {[(i.name, i.shape) for i in inputs]}")


def _check_probe(path: Path, run, shape: tuple[int, int, int, int], classes: int) -> None:
    """A run on zeros must give ``classes`` logits at half the input's height and width (the code's
    whole arithmetic, the flips' mirroring included, rests on it)."""
    try:
        out = run(np.zeros(shape, np.float32))
    except SegmentError as exc:
        raise SegmentError("model_invalid", f"{path}: does not run on a {shape} input: {exc.message}") from None
    want = (1, classes, shape[2] // 2, shape[3] // 2)
    if out.shape != want:
        raise SegmentError("model_invalid", f"{path}: output shape {out.shape} for a {shape} input, expected {want}")


def _check_image(img: object) -> np.ndarray:
    if not isinstance(img, np.ndarray) or img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
        desc = f"{img.dtype} {img.shape}" if isinstance(img, np.ndarray) else type(img).__name__
        raise SegmentError("image_invalid", f"colour image must be HxWx3 uint8 BGR, got {desc}")
    h, w = img.shape[:2]
    if not (MIN_IMAGE_SIDE_PX <= min(h, w) and max(h, w) <= MAX_IMAGE_SIDE_PX):
        raise SegmentError("image_invalid", f"colour image {w}x{h} outside {MIN_IMAGE_SIDE_PX}..{MAX_IMAGE_SIDE_PX} px")
    return img


def _check_depth(depth: object, camera: object, shape: tuple[int, int]) -> None:
    if depth is None:
        return
    if not isinstance(depth, np.ndarray) or depth.dtype != np.uint16 or depth.shape != shape:
        desc = f"{depth.dtype} {depth.shape}" if isinstance(depth, np.ndarray) else type(depth).__name__
        raise SegmentError("image_invalid", f"depth must be a uint16 array of the colour image's size {shape}, got {desc}")
    if not isinstance(camera, CameraIntrinsics) or (camera.height, camera.width) != shape:
        raise SegmentError("image_invalid", f"depth needs the colour camera's intrinsics of size {shape[::-1]}, got {camera!r}")
