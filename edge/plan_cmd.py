"""`edge plan BUNDLE [--masks DIR] [--model ONNX [--spine-model ONNX]] [--out RESULT.json] [--overlay PICTURE.png]`
(BUNDLE.md).

Exit status: 0 planned, 3 implausible or not plannable (incl. no model), 2 bad command line or bundle.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from edge.bundle import BundleError, read_bundle, read_masks
from edge.errors import EdgeError
from edge.files import output_file_refusal, write_bytes_atomic
from edge.planner import lift_plan, plan_masks
from edge.result import error_to_json, plan_to_json
from edge.segment.model_file import not_a_model_file

EXIT_OK, EXIT_USAGE, EXIT_NOT_PLANNED = 0, 2, 3
STAGES = ("load", "segment", "plan", "lift")  # timing_ms always has these and "total"; 0.0 for a stage not run


def register(p: argparse.ArgumentParser) -> None:
    p.add_argument("bundle", help="frame bundle folder")
    p.add_argument("--masks", metavar="DIR", help="use body.png, ribs.png, spine.png from DIR instead of the model")
    p.add_argument("--model", metavar="ONNX", help="segmentation model (default: the shipped one); checked against "
                                                   "the .sha256 beside it when there is one, as the cell checks model_path")
    p.add_argument("--spine-model", metavar="ONNX",
                   help="the spine pass's strip network (e.g. the spine_strip.onnx edge finetune writes beside its "
                        "model.onnx), checked against its .sha256 as the cell checks spine_model_path: with an adapted "
                        "model, what the cell runs; without it such a model plans without the spine pass")
    p.add_argument("--out", metavar="RESULT.json", help="write the result here (default: standard output)")
    p.add_argument("--overlay", metavar="PICTURE.png", help="draw regions, P1..P7 and G1..G5 on the colour image")


def _segmenter(model_path: str | None, spine_model: str | None = None):
    """The model (and the strip network given), hash-checked as the cell checks them, or
    EdgeError('model_missing') when none is shipped or installed."""
    try:
        from edge import segment

        segment.load_default  # noqa: B018 - present once a model is shipped
    except (ImportError, AttributeError) as exc:
        raise EdgeError("model_missing", f"no segmentation model in this build ({exc}); use --masks DIR") from None
    from edge.segment.model_file import read_sidecar, sidecar_path

    spine = {} if spine_model is None else {"spine_pass": (spine_model, read_sidecar(spine_model))}
    if model_path:
        expected = read_sidecar(model_path) if sidecar_path(model_path).exists() else None
        return segment.Segmenter(model_path, expected_sha256=expected, **spine)
    return segment.load_default(**spine)


def plan_once(bundle_arg: str, masks_dir: str | None, model_path: str | None,
              spine_model: str | None = None) -> tuple[dict[str, Any], Any, Any, Any]:
    """Returns (result JSON, bundle, masks, pixel plan or None). Raises BundleError for a bad bundle."""
    t0 = time.perf_counter()
    timing: dict[str, float] = {}
    # every refusal names the file by its path, as given
    bundle = read_bundle(bundle_arg, with_truth=False, prefix=os.path.join(bundle_arg, ""))
    masks = read_masks(masks_dir, bundle.size, prefix=os.path.join(masks_dir, "")) if masks_dir else None
    model_info: dict[str, Any] = {"source": "masks", "masks": masks_dir} if masks_dir else {"source": "model"}
    t1 = time.perf_counter()
    timing["load"] = (t1 - t0) * 1e3
    pixel = None
    try:
        if masks is None:
            seg = _segmenter(model_path, spine_model)
            model_info.update(file=str(seg.path), sha256=seg.sha256)
            if seg.spine_sha256 is not None:  # which strip network drew the spine's ends, as the cell records it
                model_info["spine_model"] = {"file": str(seg.spine_path), "sha256": seg.spine_sha256}
            if seg.spine_end_mm:  # the model's own calibration of the spine's ends moved them
                model_info["spine_end_mm"] = seg.spine_end_mm
            t1 = time.perf_counter()
            masks = seg.segment_bundle(bundle)
        t2 = time.perf_counter()
        timing["segment"] = (t2 - t1) * 1e3
        pixel = plan_masks(masks["body"], masks["ribs"], masks["spine"])
        t3 = time.perf_counter()
        timing["plan"] = (t3 - t2) * 1e3
        plan = lift_plan(pixel, bundle.depth_mm, bundle.camera, bundle.T_base_camera, body=masks["body"] != 0)
        timing["lift"] = (time.perf_counter() - t3) * 1e3
        timing["total"] = (time.perf_counter() - t0) * 1e3
        return plan_to_json(plan, bundle_arg, timing, model_info), bundle, masks, pixel
    except EdgeError as err:
        timing = {**dict.fromkeys(STAGES, 0.0), **timing, "total": (time.perf_counter() - t0) * 1e3}
        return error_to_json(err, bundle_arg, timing, model_info), bundle, masks, pixel


def _write(path: str, data: bytes) -> bool:
    """Write an output the user named (its folder created if need be); False, said on stderr, if it cannot be."""
    try:
        write_bytes_atomic(path, data)
        return True
    except OSError as exc:  # a file where a folder should be, no permission, a full disk
        print(f"edge plan: cannot write {path}: {exc}", file=sys.stderr)
        return False


def _can_encode_colour(suffix: str) -> bool:
    """Whether OpenCV can write a colour picture as ``suffix`` (.pgm and .pbm have a writer, for grey only)."""
    log = cv2.utils.logging
    level = log.getLogLevel()
    log.setLogLevel(log.LOG_LEVEL_SILENT)  # a refusal is ours to explain, not OpenCV's [ERROR] line
    try:
        return bool(cv2.imencode(suffix, np.zeros((2, 2, 3), np.uint8))[0])
    except cv2.error:
        return False
    finally:
        log.setLogLevel(level)


def _output_refusal(args: argparse.Namespace) -> str | None:
    """Why the outputs named cannot be written, found before any work (nothing is written when one cannot be)."""
    if args.overlay and not _can_encode_colour(Path(args.overlay).suffix or ".png"):
        return (f"cannot write an overlay as {Path(args.overlay).suffix or 'a file without a suffix'}: "
                "name a .png (or .jpg) file")
    if args.out and args.overlay and Path(args.out).resolve() == Path(args.overlay).resolve():
        return f"--out and --overlay name the same file {args.out}"
    return output_file_refusal(args.out, "--out") or output_file_refusal(args.overlay, "--overlay")


def _write_stdout(data: bytes) -> bool:
    try:
        sys.stdout.buffer.write(data)
        sys.stdout.buffer.flush()
        return True
    except (OSError, AttributeError, ValueError) as exc:  # a full disk, a closed or missing standard output
        print(f"edge plan: cannot write the result to standard output: {exc}", file=sys.stderr)
        return False


def run(args: argparse.Namespace) -> int:
    refusal = _output_refusal(args)
    if args.masks and (args.spine_model or args.model):
        flag = "--model" if args.model else "--spine-model"
        refusal = f"{flag} is for planning from the model, and with --masks no model runs: give one or the other"
    for flag, path in (("--model", args.model), ("--spine-model", args.spine_model)):
        what = not_a_model_file(path) if path else None
        if refusal is None and what:
            refusal = f"{flag} {path}: {what}"
    if refusal:
        print(f"edge plan: {refusal}", file=sys.stderr)
        return EXIT_USAGE
    try:
        result, bundle, masks, pixel = plan_once(args.bundle, args.masks, args.model, args.spine_model)
    except BundleError as err:
        print(f"edge plan: bad bundle: {err}", file=sys.stderr)
        return EXIT_USAGE
    text = json.dumps(result, indent=1).encode()
    picture = None
    if args.overlay:  # drawn and encoded before either output is written
        from edge.overlay import draw_plan

        err = None if result["ok"] else result["error"]["code"]
        img = draw_plan(bundle.color_bgr, pixel if result["ok"] else None, masks, error=err)
        ok, buf = cv2.imencode(Path(args.overlay).suffix or ".png", img)
        if not ok:
            print(f"edge plan: cannot encode overlay {args.overlay}", file=sys.stderr)
            return EXIT_USAGE
        picture = buf.tobytes()
    if not (_write(args.out, text) if args.out else _write_stdout(text + b"\n")):
        return EXIT_USAGE
    if picture is not None and not _write(args.overlay, picture):
        return EXIT_USAGE
    if result["ok"]:
        print(f"edge plan: ok, {result['timing_ms']['total']:.0f} ms", file=sys.stderr)
        return EXIT_OK
    print(f"edge plan: not planned: {result['error']['code']}: {result['error']['message']}", file=sys.stderr)
    return EXIT_NOT_PLANNED
