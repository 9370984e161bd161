"""Model quality on synthetic scenes: per-class IoU and full-pipeline success.

Full-pipeline success for one scene: the plan from the model's masks and the
plan from the truth masks (same bundle, same depth) agree on all seven key
points within ``TOLERANCE_MM`` (3-D distance, robot base frame) and on all five
curves within ``TOLERANCE_MM`` (symmetric Hausdorff distance between the
lifted polylines in x-y of the robot base frame, the table's plane), the
measure of CUTTING.md's Conditioning. A scene whose truth masks the planner
itself rejects says nothing about the model: it is counted apart, not in the rate.

Counted one by one as well (the paper's "98.4 % of cutting curves located"
counts curves): the share of key points, and of curves, within the tolerance
over all plans; a refused plan (the planner's or the confidence gate's)
locates nothing.

Two controls, the truth masks moved and compared in the same way, the
criterion's own limit on these scenes: ``truth_noise``, the spec's noise
model (edge.segment.mask_noise: smooth boundary noise of 0.7 px on all three
masks, seeded by the scene's seed), the limit CUTTING.md's Conditioning
states for the planner; and ``truth ±1 px``, the truth masks eroded and
dilated by one pixel (3×3 cross), a segmenter whose only error is one pixel
of boundary everywhere.
"""

from __future__ import annotations

import hashlib

import numpy as np

from edge.errors import PlanError
from edge.planner.types import CURVES, KEYPOINTS
from edge.segment import mask_noise

TOLERANCE_MM = 10.0
CURVE_AXES = 2  # curves are compared in x-y: the saw's path on the table, not the depth camera's noise at an edge
CLASSES = ("carcass", "ribs", "spine")
MASK_OF = {"carcass": "body", "ribs": "ribs", "spine": "spine"}


def hausdorff(a: np.ndarray, b: np.ndarray) -> float:
    """Symmetric Hausdorff distance between two point sets (N, D), (M, D)."""
    a, b = np.asarray(a, float), np.asarray(b, float)

    def directed(p: np.ndarray, q: np.ndarray) -> float:
        worst = 0.0
        for i in range(0, len(p), 512):  # bounded memory for long curves
            d2 = ((p[i : i + 512, None, :] - q[None, :, :]) ** 2).sum(-1)
            worst = max(worst, float(d2.min(1).max()))
        return worst**0.5

    return max(directed(a, b), directed(b, a))


def plan_errors(pred, truth) -> dict[str, float]:
    """Per key point (3-D distance) and per curve (Hausdorff in x-y), mm, keyed P1..P7, G1..G5."""
    out = {k: float(np.linalg.norm(np.asarray(pred.keypoints_mm[k]) - np.asarray(truth.keypoints_mm[k])))
           for k in truth.keypoints_mm}
    out.update({k: hausdorff(np.asarray(pred.curves_mm[k])[:, :CURVE_AXES], np.asarray(truth.curves_mm[k])[:, :CURVE_AXES])
                for k in truth.curves_mm})
    return out


def _worst(errors: dict[str, float], truth) -> tuple[float, float]:
    return max(errors[k] for k in truth.keypoints_mm), max(errors[k] for k in truth.curves_mm)


def _verdict(kp: float, cv: float) -> dict:
    return {"success": kp <= TOLERANCE_MM and cv <= TOLERANCE_MM, "keypoint_mm": round(kp, 2), "curve_mm": round(cv, 2)}


def iou(pred: np.ndarray, truth: np.ndarray) -> tuple[int, int]:
    return int(np.count_nonzero(pred & truth)), int(np.count_nonzero(pred | truth))


def score(seed: int | str, masks: dict[str, np.ndarray], truth: dict[str, np.ndarray], plan_fn) -> dict:
    """One scene's row: IoU per class (with the raw counts) and the plan comparison."""
    row: dict = {"seed": seed, "iou": {}, "counts": {}, "absent": []}
    for c in CLASSES:
        i, u = iou(masks[MASK_OF[c]], truth[MASK_OF[c]])
        row["counts"][c] = [i, u]
        row["iou"][c] = i / u if u else 1.0
        if not np.any(truth[MASK_OF[c]]):
            row["absent"].append(c)  # no IoU to speak of: 1 or 0 by whether the model drew any, left out of the means
    try:
        ref = plan_fn(truth)
    except PlanError as exc:
        row.update(planned=False, truth_error=exc.code)
        return row
    row["planned"] = True
    # the controls depend on the truth alone: measured whatever the model's masks give
    row["truth_noise"] = _compared(mask_noise.PERTURBATIONS["noise"](truth, np.random.default_rng(_noise_seed(seed))),
                                   ref, plan_fn)
    row["one_px"] = [_compared({k: op(v) for k, v in truth.items()}, ref, plan_fn)
                     for op in (mask_noise.erode, mask_noise.dilate)]
    row.update(_compared(masks, ref, plan_fn))
    return row


def _noise_seed(seed: int | str) -> int:
    """The noise control's seed: the scene's, or for a bundle (named, not seeded) a stable number from its name."""
    if isinstance(seed, int):
        return seed
    return int.from_bytes(hashlib.sha256(str(seed).encode()).digest()[:8], "little")


def _compared(masks: dict[str, np.ndarray], ref, plan_fn) -> dict:
    """The plan from these masks against the truth plan: verdict and per-name errors, or the refusal."""
    try:
        errors = plan_errors(plan_fn(masks), ref)
    except PlanError as exc:
        return {"success": False, "error": exc.code}
    return {**_verdict(*_worst(errors, ref)), "errors_mm": {k: round(v, 2) for k, v in errors.items()}}


def summarise(rows: list[dict]) -> dict:
    planned = [r for r in rows if r.get("planned")]
    ok = sum(1 for r in planned if r["success"])
    errors = _count(r.get("error") for r in planned)
    kp = [r["keypoint_mm"] for r in planned if "keypoint_mm" in r]
    cv = [r["curve_mm"] for r in planned if "curve_mm" in r]

    def pooled(c: str) -> float:
        u = sum(r["counts"][c][1] for r in rows)
        return sum(r["counts"][c][0] for r in rows) / u if u else 0.0

    # each class's IoU on the scenes whose truth has it
    present = {c: [r["iou"][c] for r in rows if c not in r.get("absent", ())] for c in CLASSES}
    return {
        "scenes": len(rows),
        "iou": {c: float(np.mean(v)) if v else 0.0 for c, v in present.items()},
        "iou_pooled": {c: pooled(c) for c in CLASSES},
        "iou_min": {c: float(min(v)) if v else 0.0 for c, v in present.items()},
        "class_absent": {c: len(rows) - len(v) for c, v in present.items()},
        "success_rate": ok / len(planned) if planned else 0.0,
        "planned_from_truth": len(planned),
        "truth_unplannable": len(rows) - len(planned),
        "plan_errors": errors,
        "refused_unsure": sum(1 for r in rows if r.get("unsure")),
        "keypoint_mm_median": float(np.median(kp)) if kp else None,
        "keypoint_mm_p99": float(np.percentile(kp, 99)) if kp else None,
        "curve_mm_median": float(np.median(cv)) if cv else None,
        "curve_mm_p99": float(np.percentile(cv, 99)) if cv else None,
        "tolerance_mm": TOLERANCE_MM,
        "truth_one_px": _control(planned),
        # what the cell would cut from the model's masks (a plan the gate refuses cuts nothing)
        **_within([{} if r.get("unsure") else r for r in planned]),
        "truth_noise": _noise_control(planned),
    }


def _located(entries: list[dict]) -> dict[str, float] | None:
    """Per key point and curve, and pooled over the key points and over the curves: the share of
    plans whose point or curve lies within the tolerance (a refused plan misses them all)."""
    if not entries:
        return None
    out = {k: sum(e.get("errors_mm", {}).get(k, np.inf) <= TOLERANCE_MM for e in entries) / len(entries)
           for k in KEYPOINTS + CURVES}
    out["keypoints"] = float(np.mean([out[k] for k in KEYPOINTS]))
    out["curves"] = float(np.mean([out[k] for k in CURVES]))
    return out


def _within(entries: list[dict]) -> dict:
    """The three shares within the tolerance (whole plans, key points and curves one by one) and the per-name rates."""
    loc = _located(entries)
    return {
        "plans_within_tolerance": sum(bool(e.get("success")) for e in entries) / len(entries) if entries else 0.0,
        "keypoints_within_tolerance": loc["keypoints"] if loc else 0.0,
        # the paper's "cutting curves located" counts curves one by one, not whole plans
        "curves_within_tolerance": loc["curves"] if loc else 0.0,
        "located_rate": loc,
    }


def _noise_control(planned: list[dict]) -> dict | None:
    """The truth masks under the spec's noise model, in the same figures as the model's."""
    runs = [r["truth_noise"] for r in planned if "truth_noise" in r]
    if not runs:
        return None
    return {**_within(runs), "plans": len(runs), "plan_errors": _count(c.get("error") for c in runs), **_medians(runs)}


def _medians(runs: list[dict]) -> dict[str, float | None]:
    """Median worst key-point and curve error of the control runs that planned."""
    kp = [c["keypoint_mm"] for c in runs if "keypoint_mm" in c]
    cv = [c["curve_mm"] for c in runs if "curve_mm" in c]
    return {"keypoint_mm_median": float(np.median(kp)) if kp else None,
            "curve_mm_median": float(np.median(cv)) if cv else None}


def _count(codes) -> dict[str, int]:
    out: dict[str, int] = {}
    for c in codes:
        if c:
            out[c] = out.get(c, 0) + 1
    return out


def _control(planned: list[dict]) -> dict | None:
    """Success rate and median errors of the truth ±1 px control (both variants pooled)."""
    runs = [c for r in planned for c in r.get("one_px", ())]
    if not runs:
        return None
    return {"success_rate": sum(c["success"] for c in runs) / len(runs), **_medians(runs)}


def check_labelled(folders) -> None:
    """ValueError (BundleError) unless every folder is a readable bundle with truth masks, each given once."""
    from pathlib import Path

    seen: dict[Path, str] = {}
    for folder in folders:
        key = Path(folder).resolve()
        if key in seen:
            raise ValueError(f"{folder}: given twice (as {seen[key]}): its figures would count twice")
        seen[key] = str(folder)
        truth = read_labelled(folder).truth or {}
        if not all(k in truth for k in ("body", "ribs", "spine")):
            raise ValueError(f"{folder}: no truth/ body, ribs and spine masks")


def read_labelled(folder):
    """``read_bundle`` with truth, its errors naming the bundle as well as the file: one of twenty given is
    the one to find."""
    from edge.bundle import BundleError, read_bundle

    try:
        return read_bundle(folder, with_truth=True)
    except BundleError as exc:
        if exc.file == str(folder):
            raise
        raise BundleError(f"{folder}/{exc.file}", exc.problem) from None


def score_bundles(folders, segment_fn, *, progress=None) -> list[dict]:
    """One ``score`` row per labelled bundle folder (``truth/{body,ribs,spine}.png``), planned with the
    project's planner from the bundle's own depth, camera and hand-eye.

    ``segment_fn(bundle) -> masks`` is the segmenter under test (e.g.
    ``lambda b: seg.segment_bundle(b)``); ``progress(row)`` is called after each bundle.
    The rows' ``seed`` is the folder's name; ``summarise`` gives the figures.
    """
    from pathlib import Path

    from edge.planner import plan_bundle

    check_labelled(folders)  # every bundle before the first is segmented: a bad last one costs no work
    rows = []
    for folder in folders:
        bundle = read_labelled(folder)
        truth = bundle.truth or {}
        masks = segment_fn(bundle)
        row = score(Path(folder).name, masks, {k: truth[k] for k in ("body", "ribs", "spine")},
                    lambda m, b=bundle: plan_bundle(b, m))
        row["bundle"] = str(folder)
        rows.append(row)
        if progress is not None:
            progress(row)
    return rows
