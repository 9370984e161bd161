"""The spine band's two ends carried on along its axis: a plant's own labelling convention, learnt by
``edge finetune``.

A plant's labellers may end the spine in a cap past the last vertebra the
camera sees (the samples' plant does: its band runs on in tissue by about a
third of its width). A network adapted to that plant on twenty captures
learns most of the cap but still stops short at one end or the other (by up
to 14 mm there, and not at all elsewhere), and the spine's ends are key
points P4 and P5, which Γ1 and Γ2 hang on. The extension moves each end
outward by a length in mm, as a copy of the end slid along the axis, over
carcass pixels only: each pixel's slide stops where it meets the ribs, the
background or the image's edge, so the band never continues beyond them.
The length is the plant's: ``edge finetune`` chooses it on the captures it
trained on and writes it into the model file (METADATA_KEY); the generic
model has none (0: nothing moves). Millimetres, the unit of the convention and of the cut's
tolerance, become pixels by the colour camera's focal length over the
spine's own depth, so a plant's length holds at any colour mode. Pure
functions over arrays.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from edge.segment.preprocess import LABEL_CARCASS, LABEL_SPINE

METADATA_KEY = "edge.spine_end_mm"  # in the ONNX file's metadata_props: the length in mm, as decimal text
MAX_MM = 30.0  # about the band's width on the plant's carcasses: a cap longer than that is no labelling convention
MIN_PIECE_SHARE = 0.1  # pieces of the band smaller than this share of the largest are chips (as the planner's)
STEP_PX = 0.5  # the slide's step: half a pixel leaves no gaps at any angle
# No slide beyond this: 30 mm is 49 px at 3840x2160 from the cell's mount (1.1 m); more means a depth far
# from any carcass on the table, and the masks are left as the network drew them (the work grows as its square).
MAX_SLIDE_PX = 96.0


def parse_mm(text: object, where: str) -> float:
    """The length stored as text (a model's metadata), checked; ValueError naming ``where``."""
    try:
        value = float(str(text))
    except ValueError:
        raise ValueError(f"{where}: the spine end extension {text!r} is not a number (mm)") from None
    check_mm(value, where)
    return value


def check_mm(value: object, where: str) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (0.0 <= value <= MAX_MM):
        raise ValueError(f"{where}: the spine end extension must be a length from 0 to {MAX_MM:g} mm, got {value!r}")


def extend_spine_ends(labels: np.ndarray, end_mm: float, depth_mm: np.ndarray | None, camera) -> np.ndarray:
    """The labels (uint8, preprocess's classes) with the spine's two ends carried on by ``end_mm`` along
    its principal axis; the same array when there is nothing to do. Without a depth image (or none
    measured on the spine) a millimetre has no size in pixels, and nothing moves; nor where the slide
    would exceed MAX_SLIDE_PX."""
    if end_mm <= 0.0 or depth_mm is None or camera is None:
        return labels
    spine = (labels == LABEL_SPINE).view(np.uint8)
    x, y, w, h = cv2.boundingRect(spine)
    if w == 0:
        return labels
    _, pieces, stats, _ = cv2.connectedComponentsWithStats(np.ascontiguousarray(spine[y:y + h, x:x + w]), connectivity=8)
    areas = stats[1:, cv2.CC_STAT_AREA]
    keep = np.flatnonzero(areas >= MIN_PIECE_SHARE * areas.max()) + 1
    ys, xs = np.nonzero(np.isin(pieces, keep))
    ys, xs = ys + y, xs + x
    z = depth_mm[ys, xs]
    z = z[z > 0]
    if z.size == 0:
        return labels
    slide_px = end_mm * 0.5 * (camera.fx + camera.fy) / float(np.median(z))
    if slide_px > MAX_SLIDE_PX:
        return labels
    return slide_ends(labels, xs.astype(np.float64), ys.astype(np.float64), slide_px)


def slide_ends(labels: np.ndarray, xs: np.ndarray, ys: np.ndarray, slide_px: float) -> np.ndarray:
    """The band's pixels (xs, ys) slid on by ``slide_px`` at each end of their principal axis, onto carcass pixels."""
    if slide_px < STEP_PX:
        return labels
    # the principal axis as the planner takes it (CUTTING.md): only its line matters here, both ends move
    dx, dy = xs - xs.mean(), ys - ys.mean()
    alpha = 0.5 * math.atan2(2.0 * float(dx @ dy), float(dx @ dx) - float(dy @ dy))
    ca, sa = math.cos(alpha), math.sin(alpha)
    along = dx * ca + dy * sa
    out = labels.copy()
    H, W = labels.shape
    for sign in (1.0, -1.0):
        s = sign * along
        end = s >= s.max() - (2.0 * slide_px + 2.0)  # the end's own shape, slid on
        ex, ey = xs[end], ys[end]
        going = np.ones(len(ex), bool)  # each end pixel's slide, until it meets what is not carcass or spine
        for k in np.arange(STEP_PX, slide_px + 1e-9, STEP_PX):
            nx = np.rint(ex + sign * k * ca).astype(np.intp)
            ny = np.rint(ey + sign * k * sa).astype(np.intp)
            going &= (nx >= 0) & (nx < W) & (ny >= 0) & (ny < H)
            idx = np.flatnonzero(going)
            under = labels[ny[idx], nx[idx]]  # what the network drew there (the band itself is passed over)
            going[idx[(under != LABEL_CARCASS) & (under != LABEL_SPINE)]] = False
            onto = idx[under == LABEL_CARCASS]
            out[ny[onto], nx[onto]] = LABEL_SPINE
            if not going.any():
                break
    return out
