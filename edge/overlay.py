"""The plan drawn on the colour image: regions, P1..P7 and G1..G5, labelled."""

from __future__ import annotations

import cv2
import numpy as np

from edge.planner.types import PIECE_OF_CURVE, PixelPlan

# BGR
RIB_COLOUR = (255, 200, 0)  # azure: stands out on red meat
SPINE_COLOUR = (255, 255, 255)  # bone white
BODY_COLOUR = (80, 200, 80)
CURVE_COLOURS = {"G1": (0, 215, 255), "G2": (255, 255, 0), "G3": (255, 0, 255), "G4": (0, 255, 128), "G5": (0, 140, 255)}


def _label(img: np.ndarray, text: str, at: tuple[int, int], colour: tuple[int, int, int], scale: float) -> None:
    thick = max(1, int(round(2 * scale)))
    cv2.putText(img, text, at, cv2.FONT_HERSHEY_SIMPLEX, 0.6 * scale, (0, 0, 0), thick + 2, cv2.LINE_AA)
    cv2.putText(img, text, at, cv2.FONT_HERSHEY_SIMPLEX, 0.6 * scale, colour, thick, cv2.LINE_AA)


def draw_plan(color_bgr: np.ndarray, plan: PixelPlan | None, masks: dict[str, np.ndarray] | None = None,
              error: str | None = None) -> np.ndarray:
    img = color_bgr.copy()
    scale = max(1.0, img.shape[1] / 1280)
    if masks:
        tint = img.copy()
        for name, colour in (("ribs", RIB_COLOUR), ("spine", SPINE_COLOUR)):
            m = np.asarray(masks[name]) != 0
            tint[m] = colour
        img = cv2.addWeighted(tint, 0.4, img, 0.6, 0)
        body = (np.asarray(masks["body"]) != 0).astype(np.uint8)
        contours, _ = cv2.findContours(body, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        cv2.drawContours(img, contours, -1, BODY_COLOUR, max(1, int(scale)), cv2.LINE_AA)
    if plan is not None:
        thick = max(2, int(round(2 * scale)))
        for name, px in plan.curves.items():
            colour = CURVE_COLOURS[name]
            pts = np.round(px * 16).astype(np.int32).reshape(-1, 1, 2)
            cv2.polylines(img, [pts], False, colour, thick, cv2.LINE_AA, shift=4)
            mid = px[len(px) // 2]
            _label(img, f"{name} {PIECE_OF_CURVE[name]}", (int(mid[0]) + 6, int(mid[1]) - 6), colour, scale)
        placed: list[tuple[int, int]] = []
        line = int(20 * scale)
        for name, (u, v) in plan.keypoints.items():
            c = (int(round(u)), int(round(v)))
            cv2.circle(img, c, int(5 * scale), (255, 255, 255), -1, cv2.LINE_AA)
            cv2.circle(img, c, int(5 * scale), (0, 0, 0), max(1, int(scale)), cv2.LINE_AA)
            at = (c[0] + int(8 * scale), c[1] + int(18 * scale))
            # Key points a few pixels apart (P5 and P6 often are): stack their labels, don't overprint.
            while any(abs(at[0] - x) < 3 * line and abs(at[1] - y) < line for x, y in placed):
                at = (at[0], at[1] + line)
            placed.append(at)
            _label(img, name, at, (255, 255, 255), scale)
        o = plan.orientation
        _label(img, f"flip v={int(o.flip_vertical)} h={int(o.flip_horizontal)}", (10, int(28 * scale)), (255, 255, 255), scale)
    if error:
        below_flip = plan is not None  # a plan that motion refused keeps its orientation line above
        _label(img, f"NOT PLANNED: {error}", (10, int((56 if below_flip else 28) * scale)), (0, 0, 255), scale)
    return img
