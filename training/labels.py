"""Real labelled captures -> truth masks, for fine-tuning (the paper's MATLAB-labeller workflow).

The operator labels captured bundles' ``color.png`` in MATLAB's Image
Labeler with three polygon ROI labels (carcass, ribs, spine) and exports the
label data with ``jsonencode``. Two layouts are read:

1. one object per image::

       {"imageFilename": "bundle_0001/color.png",
        "labels": [{"name": "carcass", "position": [[x, y], ...]}, ...]}

   (a list of such objects is fine too);

2. the groundTruth object's shape::

       {"DataSource": ["bundle_0001/color.png", ...],
        "LabelData": [{"carcass": [[x, y], ...], "ribs": [[[x, y], ...], ...], "spine": ...}, ...]}

   where a label holds one polygon or a list of polygons.

Coordinates are MATLAB's: 1-based, (1, 1) the centre of the top-left pixel.
Label names are matched case-insensitively (carcass/body, ribs/rib,
spine/backbone/vertebrae). Several polygons of one label are united. The
masks are written to the bundle's ``truth/`` (0/255 PNG, BUNDLE.md), which
``python -m training.train --bundles ...`` then trains on.

    python -m training.labels LABELS.json [--root DIR] [--force]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import cv2
import numpy as np

NAMES = {"carcass": "body", "body": "body", "ribs": "ribs", "rib": "ribs", "ribcage": "ribs",
         "spine": "spine", "backbone": "spine", "vertebrae": "spine"}
SUBPIXEL_BITS = 4


class LabelError(ValueError):
    pass


def _polygons(value) -> list[np.ndarray]:
    """One polygon [[x, y], ...] or several [[[x, y], ...], ...] -> list of (N, 2) arrays."""
    if isinstance(value, dict):  # {"position": ...} or {"Position": ...}
        value = value.get("position", value.get("Position"))
    if not value:
        return []
    if not isinstance(value, list):
        raise LabelError(f"a polygon must be a list of [x, y] vertices, got {type(value).__name__}")
    if isinstance(value[0], list) and value[0] and not isinstance(value[0][0], list):  # one polygon
        arr = np.asarray(value, dtype=float)
        if arr.ndim != 2 or arr.shape[1] != 2:
            raise LabelError(f"a polygon must be a list of [x, y] vertices, got shape {arr.shape}")
        return [arr]
    out: list[np.ndarray] = []
    for item in value:
        out.extend(_polygons(item))
    return out


def entries(doc) -> list[tuple[str, dict[str, list[np.ndarray]]]]:
    """(image file, {mask name: polygons}) for every labelled image in the document."""
    if isinstance(doc, dict) and "DataSource" in doc and "LabelData" in doc:
        sources, rows = doc["DataSource"], doc["LabelData"]
        if isinstance(sources, dict):  # jsonencode of a groundTruthDataSource
            sources = sources.get("Source", sources.get("source"))
        if isinstance(rows, dict):
            rows = [rows]
        if not isinstance(sources, list) or len(sources) != len(rows):
            raise LabelError("DataSource and LabelData must be lists of the same length")
        items = [(src, {name: val for name, val in row.items()}) for src, row in zip(sources, rows)]
    else:
        objs = doc if isinstance(doc, list) else [doc]
        items = []
        for o in objs:
            if not isinstance(o, dict) or "imageFilename" not in o:
                raise LabelError("each entry needs 'imageFilename' and 'labels'")
            labels: dict[str, list] = {}
            for lab in o.get("labels", []):
                labels.setdefault(lab["name"], []).append(lab)
            items.append((o["imageFilename"], labels))
    out = []
    for src, labels in items:
        masks: dict[str, list[np.ndarray]] = {"body": [], "ribs": [], "spine": []}
        for name, val in labels.items():
            key = NAMES.get(str(name).strip().lower())
            if key is None:
                raise LabelError(f"{src}: unknown label {name!r} (expected carcass, ribs, spine)")
            vals = val if isinstance(val, list) and val and isinstance(val[0], dict) else [val]
            for v in vals:
                masks[key].extend(_polygons(v))
        missing = [k for k, v in masks.items() if not v]
        if missing:
            raise LabelError(f"{src}: no polygon for {', '.join(missing)}")
        out.append((str(src), masks))
    return out


def rasterise(polygons: list[np.ndarray], width: int, height: int) -> np.ndarray:
    """Union of polygons (MATLAB 1-based coordinates) as a 0/255 mask."""
    mask = np.zeros((height, width), np.uint8)
    scale = 1 << SUBPIXEL_BITS
    for poly in polygons:
        if len(poly) < 3:
            raise LabelError(f"a polygon needs 3 or more vertices, got {len(poly)}")
        pts = np.round((np.asarray(poly, float) - 1.0) * scale).astype(np.int32)
        cv2.fillPoly(mask, [pts], 255, lineType=cv2.LINE_8, shift=SUBPIXEL_BITS)
    return mask


def convert(labels_json: Path, root: Path | None = None, *, force: bool = False) -> list[Path]:
    """Write truth/ masks for every image in the file; returns the bundle folders written."""
    doc = json.loads(Path(labels_json).read_text())
    base = root if root is not None else Path(labels_json).parent
    written = []
    for src, masks in entries(doc):
        image = Path(src) if Path(src).is_absolute() else base / src
        color = cv2.imread(str(image), cv2.IMREAD_UNCHANGED)
        if color is None:
            raise LabelError(f"cannot read labelled image {image}")
        h, w = color.shape[:2]
        truth = image.parent / "truth"
        if truth.exists() and any((truth / f"{k}.png").exists() for k in masks) and not force:
            raise LabelError(f"{truth} already has masks; --force to overwrite")
        truth.mkdir(exist_ok=True)
        for key, polys in masks.items():
            if not cv2.imwrite(str(truth / f"{key}.png"), rasterise(polys, w, h)):
                raise LabelError(f"cannot write {truth / key}.png")
        written.append(image.parent)
    return written


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("labels", type=Path, help="MATLAB Image Labeler export (jsonencode)")
    p.add_argument("--root", type=Path, help="folder the image paths are relative to (default: the JSON's folder)")
    p.add_argument("--force", action="store_true", help="overwrite existing truth/ masks")
    args = p.parse_args(argv)
    try:
        done = convert(args.labels, args.root, force=args.force)
    except (LabelError, OSError, json.JSONDecodeError, KeyError) as exc:
        print(f"training.labels: {exc}", file=sys.stderr)
        return 2
    for d in done:
        print(f"wrote {d / 'truth'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
