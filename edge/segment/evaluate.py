"""Model quality on synthetic scenes: per-class IoU and full-pipeline success.

Full-pipeline success for one scene: the plan from the model's masks and the
plan from the truth masks (same bundle, same depth) agree on all seven key
points within ``TOLERANCE_MM`` (3-D distance, robot base frame) and on all five
curves within ``TOLERANCE_MM`` (symmetric Hausdorff distance between the
lifted polylines). A scene whose truth masks the planner itself rejects says
nothing about the model: it is counted apart, not in the rate.

The control ``truth ±1 px``: the same comparison for the truth masks
eroded, and dilated, by one pixel (3×3 cross), i.e. a segmenter whose only
error is one pixel of boundary everywhere. The key points are extremes of
regions and the notch is the minimum of a width profile, so a pixel can move
them by centimetres; the control's success rate is about the best that the
criterion lets any segmenter reach on these scenes.
"""

from __future__ import annotations

import cv2
import numpy as np

from edge.errors import PlanError

TOLERANCE_MM = 10.0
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
    """Per key point (3-D distance) and per curve (Hausdorff), mm, keyed P1..P7, G1..G5."""
    out = {k: float(np.linalg.norm(np.asarray(pred.keypoints_mm[k]) - np.asarray(truth.keypoints_mm[k])))
           for k in truth.keypoints_mm}
    out.update({k: hausdorff(pred.curves_mm[k], truth.curves_mm[k]) for k in truth.curves_mm})
    return out


def _worst(errors: dict[str, float], truth) -> tuple[float, float]:
    return max(errors[k] for k in truth.keypoints_mm), max(errors[k] for k in truth.curves_mm)


def compare_plans(pred, truth) -> tuple[float, float]:
    """(worst key-point error, worst curve Hausdorff), mm."""
    return _worst(plan_errors(pred, truth), truth)


def _verdict(kp: float, cv: float) -> dict:
    return {"success": kp <= TOLERANCE_MM and cv <= TOLERANCE_MM, "keypoint_mm": round(kp, 2), "curve_mm": round(cv, 2)}


def iou(pred: np.ndarray, truth: np.ndarray) -> tuple[int, int]:
    return int(np.count_nonzero(pred & truth)), int(np.count_nonzero(pred | truth))


def score(seed: int, masks: dict[str, np.ndarray], truth: dict[str, np.ndarray], plan_fn) -> dict:
    """One scene's row: IoU per class (with the raw counts) and the plan comparison."""
    row: dict = {"seed": seed, "iou": {}, "counts": {}}
    for c in CLASSES:
        i, u = iou(masks[MASK_OF[c]], truth[MASK_OF[c]])
        row["counts"][c] = [i, u]
        row["iou"][c] = i / u if u else 1.0
    try:
        ref = plan_fn(truth)
    except PlanError as exc:
        row.update(planned=False, truth_error=exc.code)
        return row
    row["planned"] = True
    try:
        got = plan_fn(masks)
    except PlanError as exc:
        row.update(success=False, error=exc.code)
        return row
    errors = plan_errors(got, ref)
    row.update(**_verdict(*_worst(errors, ref)), errors_mm={k: round(v, 2) for k, v in errors.items()})
    row["one_px"] = [_one_px(truth, op, ref, plan_fn) for op in (cv2.erode, cv2.dilate)]
    return row


_CROSS = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))


def _one_px(truth: dict[str, np.ndarray], op, ref, plan_fn) -> dict:
    """The control: the truth masks moved by one pixel of boundary, compared like the model's."""
    masks = {k: op(v.astype(np.uint8), _CROSS).astype(bool) for k, v in truth.items()}
    try:
        return _verdict(*compare_plans(plan_fn(masks), ref))
    except PlanError as exc:
        return {"success": False, "error": exc.code}


def summarise(rows: list[dict]) -> dict:
    planned = [r for r in rows if r.get("planned")]
    ok = sum(1 for r in planned if r["success"])
    errors: dict[str, int] = {}
    for r in planned:
        if "error" in r:
            errors[r["error"]] = errors.get(r["error"], 0) + 1
    kp = [r["keypoint_mm"] for r in planned if "keypoint_mm" in r]
    cv = [r["curve_mm"] for r in planned if "curve_mm" in r]

    def pooled(c: str) -> float:
        u = sum(r["counts"][c][1] for r in rows)
        return sum(r["counts"][c][0] for r in rows) / u if u else 0.0

    return {
        "scenes": len(rows),
        "iou": {c: float(np.mean([r["iou"][c] for r in rows])) if rows else 0.0 for c in CLASSES},
        "iou_pooled": {c: pooled(c) for c in CLASSES},
        "iou_min": {c: float(min(r["iou"][c] for r in rows)) if rows else 0.0 for c in CLASSES},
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
        # the paper's "cutting curves located" counts curves one by one, not whole plans
        "located_rate": _located(planned),
    }


def _located(planned: list[dict]) -> dict[str, float] | None:
    """Per key point and curve: the share of plans (refused plans count as misses) within the tolerance."""
    if not planned:
        return None
    names = sorted({k for r in planned for k in r.get("errors_mm", {})}, key=lambda k: (k[0] != "P", k))
    out = {k: sum(r.get("errors_mm", {}).get(k, np.inf) <= TOLERANCE_MM for r in planned) / len(planned) for k in names}
    curves = [k for k in names if k.startswith("G")]
    if curves:
        out["curves"] = float(np.mean([out[k] for k in curves]))
    return out


def _control(planned: list[dict]) -> dict | None:
    """Success rate and median errors of the truth ±1 px control (both variants pooled)."""
    runs = [c for r in planned for c in r.get("one_px", ())]
    if not runs:
        return None
    kp = [c["keypoint_mm"] for c in runs if "keypoint_mm" in c]
    cv = [c["curve_mm"] for c in runs if "curve_mm" in c]
    return {
        "success_rate": sum(c["success"] for c in runs) / len(runs),
        "keypoint_mm_median": float(np.median(kp)) if kp else None,
        "curve_mm_median": float(np.median(cv)) if cv else None,
    }


def score_bundles(folders, segment_fn, *, progress=None) -> list[dict]:
    """One ``score`` row per labelled bundle folder (``truth/{body,ribs,spine}.png``), planned with the
    project's planner from the bundle's own depth, camera and hand-eye.

    ``segment_fn(bundle) -> masks`` is the segmenter under test (e.g.
    ``lambda b: seg.segment_bundle(b)``); ``progress(row)`` is called after each bundle.
    The rows' ``seed`` is the folder's name; ``summarise`` gives the figures.
    """
    from pathlib import Path

    from edge.bundle import read_bundle
    from edge.planner import plan_bundle

    rows = []
    for folder in folders:
        bundle = read_bundle(folder, with_truth=True)
        truth = bundle.truth or {}
        if not all(k in truth for k in ("body", "ribs", "spine")):
            raise ValueError(f"{folder}: no truth/ body, ribs and spine masks")
        masks = segment_fn(bundle)
        row = score(Path(folder).name, masks, {k: truth[k] for k in ("body", "ribs", "spine")},
                    lambda m, b=bundle: plan_bundle(b, m))
        row["bundle"] = str(folder)
        rows.append(row)
        if progress is not None:
            progress(row)
    return rows
