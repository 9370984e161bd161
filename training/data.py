"""Training scenes and the pre-rendered cache.

Scenes come from one of two sources, both giving (colour BGR, class labels):

- ``synth``: ``edge.synth.generate_scene(seed, with_depth=False)``; training
  seeds are in ``TRAIN_SEEDS`` (1_000_000 .. 1_999_999), validation seeds in
  ``VAL_SEEDS``; evaluation (`edge eval-model`) refuses both ranges.
- ``bundles``: frame-bundle folders with ``truth/`` masks (the samples, or real
  captures labelled and converted by ``training.labels``) for fine-tuning.

The cache renders every scene once, at the training resolution, into numpy
memory maps under ``data/`` (ignored by git):

- ``crop_img/crop_lab``: the second pass's view. The crop box that the runtime
  would cut around the true carcass (``edge.segment.preprocess.crop_box``),
  widened by ``CONTEXT`` so augmentation can zoom out, shift and rotate,
  resized to ``CONTEXT x 512x288``.
- ``full_img/full_lab``: the first pass's view, the whole frame at 512x288.

Labels are resized as one-hot planes with area averaging and arg-maxed, so
boundaries stay where they are at sub-pixel level.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Callable, Iterable

import cv2
import numpy as np

from edge.segment import preprocess as pp
from edge.segment.seeds import TRAIN_SEEDS, VAL_SEEDS  # one definition, shared with eval-model
from edge.synth import GENERATOR_VERSION

LEGACY_GENERATOR = "edge.synth 1.0"  # caches written before the generator was recorded

CONTEXT = 1.40625  # the cached crop is this many times the runtime crop box (720 / 512)
CROP_SIZE = (720, 405)  # (w, h) = CONTEXT x SEGMENT_SIZE
# 16:9 whole frames at the segment pass's size; the locate pass runs smaller
# (384 px wide), inside the whole-frame views' zoom range (augment: 0.6-1.6)
FULL_SIZE = pp.SEGMENT_SIZE
CACHE_VERSION = 1

Scene = tuple[np.ndarray, np.ndarray]  # colour BGR uint8 HxWx3, labels uint8 HxW


def synth_scene(seed: int) -> Scene:
    from edge.synth import generate_scene

    b = generate_scene(seed, with_depth=False)
    t = b.truth
    return b.color_bgr, pp.labels_from_masks(t["body"], t["ribs"], t["spine"])


def bundle_scene(folder: str | Path) -> Scene:
    from edge.bundle import read_bundle

    b = read_bundle(folder)
    if not b.truth:
        raise ValueError(f"{folder}: bundle has no truth/ masks to train on")
    t = b.truth
    return b.color_bgr, pp.labels_from_masks(t["body"], t["ribs"], t["spine"])


def soft_resize_labels(labels: np.ndarray, fn: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
    """Apply a geometric resize ``fn`` to the one-hot planes and arg-max (sub-pixel faithful)."""
    onehot = np.stack([(labels == k).astype(np.float32) for k in range(4)], axis=2)
    return np.argmax(fn(onehot), axis=2).astype(np.uint8)


def views(color: np.ndarray, labels: np.ndarray) -> dict[str, np.ndarray]:
    """The two cached views of one scene."""
    H, W = labels.shape
    body = (labels != 0).astype(np.uint8)
    x, y, w, h = cv2.boundingRect(body)
    if w == 0:
        raise ValueError("scene has no carcass")
    box = pp.crop_box(x, y, w, h)
    cw, ch = int(round(box.w * CONTEXT)), int(round(box.h * CONTEXT))
    ctx = pp.Box(box.x0 - (cw - box.w) // 2, box.y0 - (ch - box.h) // 2, cw, ch)
    out = {
        "crop_img": pp.extract(color, ctx, CROP_SIZE),
        "crop_lab": soft_resize_labels(labels, lambda m: pp.extract(m, ctx, CROP_SIZE)),
    }
    if abs(W * FULL_SIZE[1] - H * FULL_SIZE[0]) > 0.01 * W * FULL_SIZE[1]:
        # not 16:9 (a 4:3 scene): letterbox into 512x288 is not worth it, take the centre band
        s = FULL_SIZE[0] / W
        band_h = int(round(FULL_SIZE[1] / s))
        y0 = (H - band_h) // 2
        color, labels = color[y0 : y0 + band_h], labels[y0 : y0 + band_h]
    out["full_img"] = pp.resize(color, FULL_SIZE)
    out["full_lab"] = soft_resize_labels(labels, lambda m: pp.resize(m, FULL_SIZE))
    return out


SHAPES = {
    "crop_img": (CROP_SIZE[1], CROP_SIZE[0], 3),
    "crop_lab": (CROP_SIZE[1], CROP_SIZE[0]),
    "full_img": (FULL_SIZE[1], FULL_SIZE[0], 3),
    "full_lab": (FULL_SIZE[1], FULL_SIZE[0]),
}


@dataclass
class Cache:
    folder: Path
    arrays: dict[str, np.ndarray]
    meta: dict

    def __len__(self) -> int:
        return self.arrays["crop_img"].shape[0]


def _render(item: tuple[str, object]) -> dict[str, np.ndarray]:
    kind, key = item
    cv2.setNumThreads(1)
    color, labels = synth_scene(int(key)) if kind == "synth" else bundle_scene(str(key))
    return views(color, labels)


def _fingerprint(bundle: Path) -> list:
    """Name, size and modification time of a bundle's files and its truth masks: a bundle relabelled or
    recaptured in the same folder is rendered again, not trained on with its old masks."""
    files = sorted(f for d in (bundle, bundle / "truth") if d.is_dir() for f in d.iterdir() if f.is_file())
    return [[str(f.relative_to(bundle)), f.stat().st_size, f.stat().st_mtime_ns] for f in files]


def build_cache(folder: str | Path, items: Iterable[tuple[str, object]], *, workers: int = 2, log=print) -> Cache:
    """Render ``items`` (("synth", seed) or ("bundles", folder)) into ``folder``; reuse it when complete and identical."""
    folder = Path(folder)
    items = [[k, str(v) if k == "bundles" else int(v)] for k, v in items]  # lists: compare equal after a JSON round trip
    # synthetic scenes are only the same scenes under the same generator version
    synth = any(k == "synth" for k, _ in items)
    want = {"version": CACHE_VERSION, "items": items, "generator": GENERATOR_VERSION if synth else None,
            "bundle_files": [_fingerprint(Path(v)) for k, v in items if k == "bundles"]}
    meta_path = folder / "meta.json"
    if meta_path.exists():
        meta = json.loads(meta_path.read_text())
        rendered_by = meta.get("generator", LEGACY_GENERATOR if synth else None)
        if (meta.get("version") == want["version"] and meta.get("items") == items and meta.get("complete")
                and rendered_by == want["generator"] and meta.get("bundle_files", []) == want["bundle_files"]):
            log(f"cache {folder}: reusing {len(items)} scenes")
            return open_cache(folder)
    folder.mkdir(parents=True, exist_ok=True)
    meta_path.unlink(missing_ok=True)  # incomplete until the last scene is written
    n = len(items)
    arrays = {
        name: np.lib.format.open_memmap(folder / f"{name}.npy", mode="w+", dtype=np.uint8, shape=(n, *shape))
        for name, shape in SHAPES.items()
    }
    t0 = time.monotonic()
    ctx = get_context("fork")
    with ctx.Pool(workers) if workers > 1 else _Serial() as pool:
        for i, v in enumerate(pool.imap(_render, items, chunksize=4)):
            for name, arr in v.items():
                arrays[name][i] = arr
            if (i + 1) % 100 == 0 or i + 1 == n:
                log(f"cache {folder}: {i + 1}/{n} scenes, {time.monotonic() - t0:.0f} s")
    for arr in arrays.values():
        arr.flush()
    meta_path.write_text(json.dumps({**want, "complete": True, "render_s": time.monotonic() - t0}))
    return open_cache(folder)


class _Serial:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def imap(self, fn, items, chunksize=1):
        return map(fn, items)


def open_cache(folder: str | Path) -> Cache:
    folder = Path(folder)
    meta = json.loads((folder / "meta.json").read_text())
    arrays = {name: np.load(folder / f"{name}.npy", mmap_mode="r") for name in SHAPES}
    return Cache(folder, arrays, meta)


def synth_items(start: int, count: int) -> list[tuple[str, int]]:
    return [("synth", s) for s in range(start, start + count)]


def bundle_items(folders: Iterable[str | Path]) -> list[tuple[str, str]]:
    return [("bundles", os.fspath(f)) for f in folders]
