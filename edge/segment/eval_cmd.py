"""`edge eval-model`: the model's IoU and full-pipeline success on fresh synthetic scenes or labelled bundles.

    edge eval-model --count 500 --seed 5000000 [--json FILE] [--model ONNX] [--size 1280x720] [--no-refine]
                    [--no-depth] [--flips 1|2|4] [--spine-pass auto|on|off] [--spine-model ONNX] [--spine-end-mm MM]
    edge eval-model --bundles DIR... [--json FILE] [--model ONNX] [--no-refine] [--no-depth] [--flips 1|2|4]
                    [--spine-pass auto|on|off] [--spine-model ONNX] [--spine-end-mm MM]

Seeds are ``seed .. seed + count - 1``; ranges the model trained or validated
on (edge.segment.seeds) are refused. ``--bundles``: frame bundles with
``truth/`` masks (a plant's labelled captures, the spec samples), planned with
their own depth, intrinsics and hand-eye; ``evaluate_bundles`` is the same
evaluation for other code (``edge finetune``'s before/after figures). Exit 0
after a completed evaluation (whatever the numbers), 2 for a bad command line,
model or bundle.

Within the tolerance (10 mm) means as CUTTING.md's Conditioning: a key point
in 3-D, a curve by its Hausdorff distance in x-y of the robot base frame, both
against the plan from the same scene's truth masks (edge.segment.evaluate).
The summary's keys (``--json`` adds ``per_scene``, one row per scene):

    scenes, iou, iou_pooled, iou_min     per class: carcass, ribs, spine (iou, iou_min: over the scenes
                                         whose truth has the class; class_absent counts the others)
    planned_from_truth, truth_unplannable
                                    scenes counted / left out (truth masks refused)
    plans_within_tolerance          whole plans: all of P1..P7 and G1..G5 within (= success_rate)
    keypoints_within_tolerance      key points within, one by one, over all plans
    curves_within_tolerance         curves within, one by one (the paper's 98.4 % of curves located)
    located_rate                    the same per name (P1..P7, G1..G5) and pooled (keypoints, curves)
    success_rate                    = plans_within_tolerance
    refused_unsure, plan_errors     plans refused by the confidence gate / by the planner (codes);
                                    a refused plan locates nothing
    keypoint_mm_median, keypoint_mm_p99, curve_mm_median, curve_mm_p99
                                    of each plan's worst key point / curve
    truth_noise                     the control: the truth masks under the spec's noise model
                                    (0.7 px smooth boundary noise), the planner's own limit:
                                    plans_within_tolerance, keypoints_within_tolerance,
                                    curves_within_tolerance, located_rate, plans, plan_errors,
                                    keypoint_mm_median, curve_mm_median
    truth_one_px                    the control: the truth masks eroded and dilated by 1 px:
                                    success_rate, keypoint_mm_median, curve_mm_median
    tolerance_mm, model, refine_edges, use_depth, flips, spine_pass, spine_model (with the pass on: the
                                    strip network's file and SHA-256), spine_end_mm (the ends' extension:
                                    the model's own unless --spine-end-mm), seeds, size, segment_ms_median, wall_s
                                    (--bundles: bundles, the folders, instead of seeds, size,
                                    segment_ms_median and wall_s)
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from edge.files import folder_holding, output_file_refusal, write_json_atomic
from edge.errors import EdgeError
from edge.segment.infer import DEFAULT_FLIPS, DEFAULT_SPINE_PASS
from edge.segment.infer import SPINE_PASS_SETTINGS as SPINE_PASS


def register(p: argparse.ArgumentParser) -> None:
    p.add_argument("--count", type=int, help="number of synthetic scenes")
    p.add_argument("--seed", type=int, help="first scene seed (outside the training ranges)")
    p.add_argument("--bundles", nargs="+", metavar="DIR", help="labelled frame bundles (truth/) instead of synthetic scenes")
    p.add_argument("--json", metavar="FILE", help="write the summary (and per-scene rows) here")
    p.add_argument("--model", metavar="ONNX", help="model file (default: the shipped one, hash-checked)")
    p.add_argument("--threads", type=int, default=2, help="onnxruntime intra-op threads")
    p.add_argument("--size", default="1280x720", help="colour resolution WxH of the generated scenes")
    p.add_argument("--workers", type=int, default=1, help="processes (each with its own session of --threads threads)")
    p.add_argument("--quiet", action="store_true", help="no per-scene progress lines")
    p.add_argument("--no-refine", dest="refine_edges", action="store_false",
                   help="score the network's own boundaries, without the edge refinement the cell uses by default")
    p.add_argument("--no-depth", dest="use_depth", action="store_false",
                   help="the network's body alone, without the height above the table the cell uses by default")
    p.add_argument("--flips", type=int, default=DEFAULT_FLIPS, choices=(1, 2, 4),
                   help="average the segment pass over its mirror images where the ribs and spine are (the cell's [segmenter] flips; default %(default)s)")
    p.add_argument("--spine-pass", default="auto", choices=tuple(SPINE_PASS),
                   help="the strip network's second look at the spine (the cell's [segmenter] spine_pass): auto = with "
                        "the shipped segment model only (default), on, off")
    p.add_argument("--spine-model", metavar="ONNX",
                   help="this strip network in the spine pass instead of the shipped one (its SHA-256 reported, not "
                        "checked; implies --spine-pass on)")
    p.add_argument("--spine-end-mm", type=float, metavar="MM",
                   help="carry the spine's two ends on by MM along its axis (edge.segment.spine_ends; with depth only) "
                        "instead of what the model file records (edge finetune's choice; none for the shipped model)")


def _size(text: str) -> tuple[int, int]:
    from edge.bundle import COLOUR_MODES_TEXT, is_colour_mode

    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ValueError(f"--size must be WxH, got {text!r}") from None
    if not is_colour_mode(w, h):
        raise ValueError(f"--size {w}x{h} is not one of the Kinect's colour modes {COLOUR_MODES_TEXT}")
    return w, h


def table(summary: dict) -> str:
    targets = {"carcass": 0.99, "ribs": 0.97, "spine": 0.96}
    lines = [f"{'class':<10}{'IoU mean':>10}{'pooled':>9}{'worst':>9}{'target':>9}",
             "-" * 47]
    for c, t in targets.items():
        lines.append(f"{c:<10}{summary['iou'][c] * 100:>9.2f}%{summary['iou_pooled'][c] * 100:>8.2f}%"
                     f"{summary['iou_min'][c] * 100:>8.2f}%{t * 100:>8.0f}%")
    n = summary["planned_from_truth"]
    tol = summary["tolerance_mm"]
    lines.append("-" * 47)
    lines.append(f"within {tol:.0f} mm of the truth plan (key points in 3-D, curves in x-y), {n} scenes:")
    lines.append(_shares("model masks", summary) + " (paper: 98.4 % of curves)")
    noise = summary.get("truth_noise")
    if noise:
        lines.append(_shares("truth + 0.7 px noise", noise) + " (the control: the planner's own limit)")
    if summary["keypoint_mm_median"] is not None:
        lines.append(f"worst key point per plan: median {summary['keypoint_mm_median']:.2f} mm, p99 {summary['keypoint_mm_p99']:.2f} mm; "
                     f"worst curve: median {summary['curve_mm_median']:.2f} mm, p99 {summary['curve_mm_p99']:.2f} mm")
    loc = summary.get("located_rate")
    if loc:
        lines.append("located one by one: " + ", ".join(f"{k} {v * 100:.0f} %" for k, v in loc.items()
                                                         if k not in ("keypoints", "curves")))
    if noise and noise["located_rate"]:
        lines.append("  control (noise):  " + ", ".join(f"{k} {v * 100:.0f} %" for k, v in noise["located_rate"].items()
                                                        if k not in ("keypoints", "curves")))
    ctl = summary.get("truth_one_px")
    if ctl:
        kp = "-" if ctl["keypoint_mm_median"] is None else f"{ctl['keypoint_mm_median']:.2f} mm"
        cv = "-" if ctl["curve_mm_median"] is None else f"{ctl['curve_mm_median']:.2f} mm"
        lines.append(f"control, the truth masks eroded/dilated by 1 px: whole plans {ctl['success_rate'] * 100:.1f} %, "
                     f"worst key point median {kp}, worst curve median {cv}")
    if summary["truth_unplannable"]:
        lines.append(f"{summary['truth_unplannable']} scene(s) not counted: the planner rejects their truth masks")
    if summary.get("refused_unsure"):
        lines.append(f"refused by the confidence gate (segmentation_unsure, nothing cut): {summary['refused_unsure']} scene(s)")
    if summary["plan_errors"]:
        lines.append(f"plans refused on model masks: {summary['plan_errors']}")
    return "\n".join(lines)


def _shares(label: str, s: dict) -> str:
    return (f"  {label:<22} whole plans {s['plans_within_tolerance'] * 100:5.1f} %, key points "
            f"{s['keypoints_within_tolerance'] * 100:5.1f} %, curves {s['curves_within_tolerance'] * 100:5.1f} %")


_worker: dict = {}


def gate(row: dict, confidence: dict[str, float] | None) -> dict:
    """Record what the cell's confidence gate (the default thresholds) says of these masks.

    A refused scene is not a success (nothing is cut) but is safe: the cell faults.
    """
    from edge.segment.infer import MIN_CONFIDENCE, unsure_classes

    row["confidence"] = None if confidence is None else {k: round(v, 4) for k, v in confidence.items()}
    row["unsure"] = confidence is not None and bool(unsure_classes(confidence, MIN_CONFIDENCE))
    if row["unsure"] and row.get("success"):
        row["success"] = False
    return row


def _init_worker(model: str | None, threads: int, size: tuple[int, int], refine_edges: bool = True,
                 use_depth: bool = True, flips: int = DEFAULT_FLIPS, spine_pass: bool | None = DEFAULT_SPINE_PASS,
                 spine_end_mm: float | None = None) -> None:
    from edge.segment import Segmenter, load_default

    # no gate inside: the masks are scored either way, the gate's verdict is recorded beside them
    opts = {"intra_op_threads": threads, "min_confidence": {}, "refine_edges": refine_edges, "flips": flips,
            "spine_pass": spine_pass, "spine_end_mm": spine_end_mm}
    _worker["seg"] = Segmenter(model, **opts) if model else load_default(**opts)
    _worker["size"] = size
    _worker["use_depth"] = use_depth


def _eval_seed(seed: int) -> dict:
    from edge.planner import plan_bundle
    from edge.segment.evaluate import score
    from edge.synth import generate_scene

    bundle = generate_scene(seed, size=_worker["size"], with_depth=True)
    t = time.perf_counter()
    masks = _worker["seg"].segment_bundle(bundle, _worker["use_depth"])
    seg_ms = (time.perf_counter() - t) * 1e3
    truth = {k: bundle.truth[k] for k in ("body", "ribs", "spine")}
    row = score(seed, masks, truth, lambda m: plan_bundle(bundle, m))
    row["segment_ms"] = round(seg_ms, 2)
    return gate(row, _worker["seg"].last_confidence)


def evaluate_bundles(model: str | None, folders, *, threads: int = 2, refine_edges: bool = True,
                     use_depth: bool = True, flips: int = DEFAULT_FLIPS, spine_pass: bool | None = DEFAULT_SPINE_PASS,
                     spine_end_mm: float | None = None, progress=None) -> tuple[list[dict], dict]:
    """Rows and summary (edge.segment.evaluate.summarise) of a model on labelled bundles, segmented as the
    cell does and scored by ``score_bundles``, with the confidence gate's verdict beside each row.

    ``model``: an ONNX file (its SHA-256 reported, not checked), None for the shipped one (checked).
    ``spine_end_mm``: the Segmenter's (None: what the model file records).
    ``progress(line)`` after each bundle. Raises ValueError / EdgeError for a bundle without truth or a
    model that does not load.
    """
    from edge.segment.evaluate import score_bundles, summarise

    _init_worker(model, threads, (0, 0), refine_edges, use_depth, flips, spine_pass, spine_end_mm)
    seg = _worker["seg"]
    confidence = []

    def segment_fn(bundle):
        masks = seg.segment_bundle(bundle, use_depth)
        confidence.append(seg.last_confidence)
        return masks

    rows = score_bundles(folders, segment_fn, progress=None if progress is None else lambda r: progress(_progress_line(r)))
    rows = [gate(r, c) for r, c in zip(rows, confidence)]
    summary = summarise(rows)
    summary.update(_settings(seg, use_depth), bundles=[str(f) for f in folders])
    return rows, summary


def _settings(seg, use_depth: bool) -> dict:
    """How the masks were made, for the summary: the model and the Segmenter's options."""
    out = {"model": {"file": str(seg.path), "sha256": seg.sha256}, "refine_edges": seg.refine_edges,
           "use_depth": use_depth, "flips": seg.flips, "spine_pass": seg.spine_sha256 is not None,
           "spine_end_mm": seg.spine_end_mm if use_depth else 0.0}  # without depth nothing is carried on
    if seg.spine_sha256 is not None:
        out["spine_model"] = {"file": str(seg.spine_path), "sha256": seg.spine_sha256}
    return out


def _spine_pass(args: argparse.Namespace) -> bool | tuple[str, None] | None:
    """The Segmenter's spine_pass from --spine-pass and --spine-model; ValueError for the two at odds."""
    if args.spine_model is None:
        return SPINE_PASS[args.spine_pass]
    if args.spine_pass == "off":
        raise ValueError("--spine-model needs the spine pass: not with --spine-pass off")
    return (args.spine_model, None)


def _progress_line(row: dict) -> str:
    status = "ok" if row.get("success") else row.get("error") or row.get("truth_error") or "off"
    return (f"{'seed' if isinstance(row['seed'], int) else 'bundle'} {row['seed']}: IoU carcass {row['iou']['carcass']:.4f} "
            f"ribs {row['iou']['ribs']:.4f} spine {row['iou']['spine']:.4f}  plan {status} {row.get('keypoint_mm', '')} "
            f"{row.get('curve_mm', '')}")


def _run_bundles(args: argparse.Namespace) -> int:
    try:
        rows, summary = evaluate_bundles(args.model, args.bundles, threads=args.threads, refine_edges=args.refine_edges,
                                         use_depth=args.use_depth, flips=args.flips, spine_pass=_spine_pass(args),
                                         spine_end_mm=args.spine_end_mm,
                                         progress=None if args.quiet else lambda line: print(line, flush=True))
    except (ValueError, EdgeError) as exc:
        print(f"edge eval-model: {exc}", file=sys.stderr)
        return 2
    return _report(f"{len(rows)} bundles", summary, rows, args.json)


def _report(what: str, summary: dict, rows: list[dict], json_path: str | None) -> int:
    model = summary["model"]
    print(f"\n{what}, model {Path(model['file']).name} ({model['sha256'][:12]}), "
          f"edge refinement {'on' if summary['refine_edges'] else 'off'}, depth {'on' if summary['use_depth'] else 'off'}, "
          f"flips {summary['flips']}, spine pass {_spine_words(summary)}"
          + (f", spine ends carried on {summary['spine_end_mm']:g} mm" if summary.get("spine_end_mm") else ""))
    print(table(summary))
    if json_path:
        try:
            write_json_atomic(json_path, {**summary, "per_scene": rows})
        except OSError as exc:
            print(f"edge eval-model: cannot write {json_path}: {exc}", file=sys.stderr)
            return 2
    return 0


def _spine_words(summary: dict) -> str:
    if not summary["spine_pass"]:
        return "off"
    spine = summary.get("spine_model")
    return f"on ({Path(spine['file']).name}, {spine['sha256'][:12]})" if spine else "on"


def run(args: argparse.Namespace) -> int:
    from edge.segment.evaluate import summarise
    from edge.segment.seeds import overlaps_reserved

    refusal = output_file_refusal(args.json, "--json")
    if args.spine_end_mm is not None and not args.use_depth:
        refusal = "--spine-end-mm needs the depth (a millimetre has no size in pixels without it): drop --no-depth"
    if refusal:
        print(f"edge eval-model: {refusal}", file=sys.stderr)
        return 2

    if args.bundles:
        bundle = folder_holding(args.json, args.bundles) if args.json else None
        if bundle is not None:
            print(f"edge eval-model: --json {args.json} is inside the bundle {bundle}, which it scores; "
                  "name a file elsewhere", file=sys.stderr)
            return 2
        if args.count is not None or args.seed is not None:
            print("edge eval-model: give either --bundles or --count/--seed, not both", file=sys.stderr)
            return 2
        return _run_bundles(args)
    if args.count is None or args.seed is None:
        print("edge eval-model: --count and --seed are required (or --bundles)", file=sys.stderr)
        return 2
    if args.count < 1 or args.workers < 1 or args.seed < 0:
        print("edge eval-model: --count and --workers must be at least 1, --seed at least 0", file=sys.stderr)
        return 2
    clash = overlaps_reserved(args.seed, args.count)
    if clash is not None:
        print(f"edge eval-model: seeds {args.seed}..{args.seed + args.count - 1} overlap the training/validation "
              f"range {clash.start}..{clash.stop - 1}; pick seeds outside it", file=sys.stderr)
        return 2
    try:
        size = _size(args.size)
        spine_pass = _spine_pass(args)
        _init_worker(args.model, args.threads, size, args.refine_edges, args.use_depth, args.flips,
                     spine_pass, args.spine_end_mm)  # also checks the model before any worker starts
    except (ValueError, EdgeError) as exc:
        print(f"edge eval-model: {exc}", file=sys.stderr)
        return 2
    seg = _worker["seg"]
    seeds = range(args.seed, args.seed + args.count)
    t0 = time.monotonic()
    rows = []
    if args.workers == 1:
        results = map(_eval_seed, seeds)
        pool = None
    else:
        from multiprocessing import get_context

        pool = get_context("spawn").Pool(args.workers, _init_worker, (args.model, args.threads, size, args.refine_edges,
                                                                      args.use_depth, args.flips, spine_pass,
                                                                      args.spine_end_mm))
        results = pool.imap(_eval_seed, seeds)
    try:
        for row in results:
            rows.append(row)
            if not args.quiet:
                print(_progress_line(row), flush=True)
    finally:
        if pool is not None:
            pool.close()
            pool.join()
    summary = summarise(rows)
    seg_ms = sorted(r["segment_ms"] for r in rows)
    summary.update(_settings(seg, args.use_depth), seeds=[args.seed, args.seed + args.count - 1], size=list(size),
                   segment_ms_median=seg_ms[len(seg_ms) // 2], wall_s=round(time.monotonic() - t0, 1))
    return _report(f"{args.count} scenes, seeds {args.seed}..{args.seed + args.count - 1}, {size[0]}x{size[1]}",
                   summary, rows, args.json)
