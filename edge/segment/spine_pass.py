"""The spine pass: a small network's close look at the spine band, merged into the segment pass's leads.

The segment pass finds the band; its ends are where it errs on carcasses it
was not trained on (a thick lumbar end left out, a band ended early), and the
spine's ends are key points P4 and P5. The strip (edge.segment.spine_strip)
is cut around the band the segment pass found, run on past its ends, at 1.5 times
that pass's resolution; the strip network gives every strip pixel the lead of
spine over not-spine. Inside the strip the spine's lead moves halfway
(VERDICT_WEIGHT) to the best other class's plus that verdict; towards the
strip's edges it blends back to the segment pass's own leads. Pure functions
over arrays: the network is a callable.
"""

from __future__ import annotations

from typing import Callable

import cv2
import numpy as np

from edge.segment import preprocess as pp
from edge.segment import spine_strip as ss

BLEND_STRIP_PX = 8  # strip px over which the strip's verdict fades out towards its edges
# How far the strip's verdict moves the spine's lead (1 = replaces it). Chosen on 40 own
# scenes of generator 1.6 (seeds 6 000 100 ...): 1.0 lost 1.3 points of spine IoU and 9 of
# curves located against the segment pass alone, 0.5 gained 0.25 and lost 1 (plans -2.5,
# within the crop box's noise); the two passes err in different places, so their mean wins.
VERDICT_WEIGHT = 0.5
RunNet = Callable[[np.ndarray], np.ndarray]  # (1, 3, h, w) float32 BGR -> (1, 2, h/2, w/2) logits


def strip_of_labels(labels_low: np.ndarray, box: pp.Box) -> ss.Strip | None:
    """The strip around the spine cells of the segment pass's (h, w) class labels of ``box`` (its
    logits' arg-max); None without a spine."""
    lh, lw = labels_low.shape
    cy, cx = np.nonzero(labels_low == pp.LABEL_SPINE)
    sx, sy = box.w / lw, box.h / lh  # frame px per logit cell
    xs = box.x0 + (cx + 0.5) * sx - 0.5
    ys = box.y0 + (cy + 0.5) * sy - 0.5
    return ss.fit_strip(xs, ys, box.w / (ss.STRIP_SCALE * pp.SEGMENT_SIZE[0]))


def strip_lead(run: RunNet, color_bgr: np.ndarray, strip: ss.Strip) -> np.ndarray:
    """(height/2, width/2) float32: the network's lead of spine over not-spine along the strip."""
    map_x, map_y = ss.frame_maps(strip)
    img = cv2.remap(color_bgr, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    out = run(pp.to_input(img))[0]
    return np.subtract(out[1], out[0], dtype=np.float32)


def _edge_weight(i: np.ndarray, j: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """1 well inside the strip, falling to 0 at its edges over BLEND_STRIP_PX; 0 outside."""
    w, h = size
    d = np.minimum(np.minimum(i + 0.5, w - 0.5 - i), np.minimum(j + 0.5, h - 0.5 - j))
    return np.clip(d / BLEND_STRIP_PX, 0.0, 1.0).astype(np.float32)


def merge(leads: list[np.ndarray], strip: ss.Strip, lead_half: np.ndarray,
          x0: float, y0: float, step: tuple[float, float]) -> None:
    """In place on the segment pass's leads over the background (carcass, ribs, spine), sampled at
    frame pixels (x0 + step_x * i, y0 + step_y * j): inside the strip the spine's lead moves by
    VERDICT_WEIGHT towards the best of carcass and ribs plus the strip's verdict, less towards
    the strip's edges."""
    gh, gw = leads[0].shape
    fx0, fy0, fx1, fy1 = ss.frame_bounds(strip)
    i0, i1 = max(0, int(np.floor((fx0 - x0) / step[0]))), min(gw, int(np.ceil((fx1 - x0) / step[0])) + 1)
    j0, j1 = max(0, int(np.floor((fy0 - y0) / step[1]))), min(gh, int(np.ceil((fy1 - y0) / step[1])) + 1)
    if i1 <= i0 or j1 <= j0:
        return
    gx = x0 + step[0] * np.arange(i0, i1, dtype=np.float64)
    gy = y0 + step[1] * np.arange(j0, j1, dtype=np.float64)
    si, sj = ss.strip_coords(strip, gx[None, :], gy[:, None])
    weight = _edge_weight(si, sj, strip.size)
    weight *= np.float32(VERDICT_WEIGHT)
    # strip px -> cells of the network's half-resolution output (pixel-centre convention)
    verdict = cv2.remap(lead_half, (si + 0.5) * 0.5 - 0.5, (sj + 0.5) * 0.5 - 0.5, cv2.INTER_LINEAR,
                        borderMode=cv2.BORDER_REPLICATE)
    carcass, ribs, spine = (p[j0:j1, i0:i1] for p in leads)
    target = np.maximum(carcass, ribs)
    target += verdict
    target -= spine
    target *= weight
    spine += target  # spine + weight * (best other + verdict - spine)
