"""Robot positions for the calibration: from a file, or read from the MCU link at each capture.

A positions file names, for each capture folder, the robot's tool-point
position in the base frame (mm) when it was taken:

- JSON: ``{"marker_offset_mm": [x, y, z],            (optional)
           "positions": [{"capture": "capture_00", "robot_mm": [x, y, z]}, ...]}``
- CSV:  a header ``capture,x_mm,y_mm,z_mm`` then one row per capture.

Faults raise CalibrationError("positions_invalid", ...) naming the file and line.
"""

from __future__ import annotations

import csv
import json
import math
import os
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from edge.files import write_json_atomic

from .handeye import CalibrationError


def _xyz(values, where: str, text: bool = False) -> np.ndarray:
    """Three finite numbers: a JSON list of numbers (not a string, whose characters would pass
    one by one, nor booleans), or ``text``: the CSV's three cells."""
    shown = str(values)[:60]
    ok_types = (str,) if text else (int, float)
    if (not isinstance(values, (list, tuple)) or len(values) != 3
            or any(isinstance(x, bool) or not isinstance(x, ok_types) for x in values)):
        raise CalibrationError("positions_invalid", f"{where}: position must be a list of 3 numbers, got {shown}")
    try:
        v = [float(x) for x in values]
    except (ValueError, OverflowError):  # a CSV cell that is no number; an integer no float holds
        raise CalibrationError("positions_invalid", f"{where}: position must be 3 numbers, got {shown}") from None
    if not all(math.isfinite(x) for x in v):
        raise CalibrationError("positions_invalid", f"{where}: position must be 3 finite numbers, got {shown}")
    return np.array(v)


def load_positions(path: str | os.PathLike) -> tuple[dict[str, np.ndarray], np.ndarray | None]:
    """-> ({capture name: robot_mm (3,)}, marker_offset_mm or None)."""
    p = Path(path)
    if not p.is_file():
        raise CalibrationError("positions_invalid", f"{p}: no such positions file")
    out: dict[str, np.ndarray] = {}
    offset = None
    try:
        text = p.read_text(encoding="utf-8-sig")  # a spreadsheet's CSV may start with a byte-order mark
    except UnicodeDecodeError:
        raise CalibrationError("positions_invalid", f"{p}: not a text file") from None
    if p.suffix.lower() == ".csv":
        try:
            rows = list(csv.reader(text.splitlines()))
        except csv.Error as exc:  # a field over the csv module's limit (a stray quote swallowing the file)
            raise CalibrationError("positions_invalid", f"{p}: not a readable CSV ({exc})") from None
        if not rows or [c.strip() for c in rows[0]] != ["capture", "x_mm", "y_mm", "z_mm"]:
            raise CalibrationError("positions_invalid", f"{p}: first line must be 'capture,x_mm,y_mm,z_mm'")
        entries = [(r[0].strip() if r else "", r[1:], f"{p}:{i + 2}") for i, r in enumerate(rows[1:]) if any(c.strip() for c in r)]
    else:
        try:
            obj = json.loads(text)
        except (ValueError, RecursionError) as exc:  # JSONDecodeError, 5 000-digit numbers, deep nesting
            raise CalibrationError("positions_invalid", f"{p}: malformed JSON ({str(exc)[:120]})") from None
        if not isinstance(obj, dict) or not isinstance(obj.get("positions"), list):
            raise CalibrationError("positions_invalid", f"{p}: must be an object with a 'positions' list")
        if obj.get("marker_offset_mm") is not None:
            offset = _xyz(obj["marker_offset_mm"], f"{p}: marker_offset_mm")
        entries = []
        for i, e in enumerate(obj["positions"]):
            if not isinstance(e, dict):
                raise CalibrationError("positions_invalid", f"{p}: positions[{i}] must be an object")
            entries.append((e.get("capture"), e.get("robot_mm"), f"{p}: positions[{i}]"))
    csv_rows = p.suffix.lower() == ".csv"
    for name, xyz, where in entries:
        if not isinstance(name, str) or not name:
            raise CalibrationError("positions_invalid", f"{where}: missing capture name")
        if name in out:
            raise CalibrationError("positions_invalid", f"{where}: capture {name!r} listed twice")
        out[name] = _xyz(xyz, where, text=csv_rows)
    return out, offset


def write_positions(path: str | os.PathLike, positions: dict[str, Sequence[float]],
                    marker_offset_mm: Sequence[float] | None = None) -> None:
    """Write a positions JSON atomically (temp file, fsync, rename)."""
    obj: dict = {"positions": [{"capture": k, "robot_mm": [round(float(x), 4) for x in v]} for k, v in positions.items()]}
    if marker_offset_mm is not None:
        obj = {"marker_offset_mm": [round(float(x), 4) for x in marker_offset_mm], **obj}
    write_json_atomic(path, obj)


def read_settled_position(read_position_mm: Callable[[], Sequence[float]], reads: int = 3,
                          tol_mm: float = 0.05, interval_s: float = 0.05, timeout_s: float = 5.0,
                          sleep: Callable[[float], None] = time.sleep) -> np.ndarray:
    """The hook for the MCU link: the robot's position once it has stopped moving.

    ``read_position_mm`` returns the current tool-point position (e.g. the
    MCU link's position report). It is read until ``reads`` consecutive
    readings agree within ``tol_mm``, so a capture is never paired with a
    position taken while the axes were still settling.
    """
    deadline = time.monotonic() + timeout_s
    window: list[np.ndarray] = []
    while True:
        window.append(_xyz(read_position_mm(), "robot position"))
        window = window[-reads:]
        if len(window) == reads and np.ptp(np.array(window), axis=0).max() <= tol_mm:
            return np.mean(window, axis=0)
        if time.monotonic() > deadline:
            raise CalibrationError("position_not_settled", f"robot position did not settle within {tol_mm:g} mm in {timeout_s:g} s")
        sleep(interval_s)
