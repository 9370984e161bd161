"""Positions files and the MCU-link hook."""

from __future__ import annotations

import numpy as np
import pytest

from edge.calib.handeye import CalibrationError
from edge.calib.positions import load_positions, read_settled_position, write_positions


def test_json_roundtrip_with_offset(tmp_path):
    f = tmp_path / "positions.json"
    write_positions(f, {"capture_00": [1.0, 2.0, 3.0], "capture_01": [4.0, 5.0, 6.5]}, [0.0, 0.0, -120.0])
    pos, offset = load_positions(f)
    assert list(pos) == ["capture_00", "capture_01"]
    assert np.allclose(pos["capture_01"], [4.0, 5.0, 6.5]) and np.allclose(offset, [0, 0, -120])


def test_csv(tmp_path):
    f = tmp_path / "positions.csv"
    f.write_text("capture,x_mm,y_mm,z_mm\ncap_a,1,2,3\n\ncap_b,4.5,5,6\n")
    pos, offset = load_positions(f)
    assert offset is None and np.allclose(pos["cap_b"], [4.5, 5, 6])


@pytest.mark.parametrize("name,text,needle", [
    ("p.csv", "name,x,y,z\na,1,2,3\n", "first line"),
    ("p.csv", "capture,x_mm,y_mm,z_mm\na,1,2\n", "p.csv:2"),
    ("p.csv", "capture,x_mm,y_mm,z_mm\na,1,2,3\na,1,2,3\n", "twice"),
    ("p.json", '{"positions": [{"capture": "a", "robot_mm": [1, "x", 3]}]}', "3 numbers"),
    ("p.json", '{"positions": [{"robot_mm": [1, 2, 3]}]}', "capture name"),
    ("p.json", '{"positions": [{"capture": "a", "robot_mm": [1, 2, NaN]}]}', "finite"),
    ("p.json", "[1, 2]", "'positions' list"),
    ("p.json", "{", "malformed"),
    ("p.json", '{"positions": [{"capture": "a", "robot_mm": [1e1, 2, %s]}]}' % ("9" * 400), "3 numbers"),
    ("p.json", '{"positions": [{"capture": "a", "robot_mm": [1, 2, %s]}]}' % ("9" * 5000), "malformed"),
    ("p.json", "[" * 200000, "malformed"),                                     # before: RecursionError
    ("p.json", '{"positions": [{"capture": "a", "robot_mm": "555"}]}', "list of 3 numbers"),  # before: 5, 5, 5
    ("p.json", '{"positions": [{"capture": "a", "robot_mm": [true, false, 1]}]}', "list of 3 numbers"),
    ("p.json", '{"marker_offset_mm": "000", "positions": []}', "list of 3 numbers"),  # before: a zero offset
    ("p.csv", "capture,x_mm,y_mm,z_mm\na," + "1" * 140000 + ",2,3\n", "not a readable CSV"),  # before: _csv.Error
])
def test_bad_files_are_refused_with_the_place(tmp_path, name, text, needle):
    f = tmp_path / name
    f.write_text(text)
    with pytest.raises(CalibrationError) as e:
        load_positions(f)
    assert e.value.code == "positions_invalid" and needle in e.value.message


def test_a_spreadsheets_csv_with_a_byte_order_mark_is_read(tmp_path):
    f = tmp_path / "positions.csv"
    f.write_bytes("\ufeffcapture,x_mm,y_mm,z_mm\ncap_a,1,2,3\n".encode("utf-8"))
    assert np.allclose(load_positions(f)[0]["cap_a"], [1, 2, 3])  # before: 'first line must be ...'


def test_link_hook_waits_until_the_axes_have_settled():
    readings = iter([[10.0, 0, 0], [10.4, 0, 0], [10.5, 0, 0], [10.51, 0, 0], [10.5, 0, 0], [99.0, 0, 0]])
    pos = read_settled_position(lambda: next(readings), reads=3, tol_mm=0.05, sleep=lambda s: None)
    assert pos[0] == pytest.approx(10.503, abs=0.001)


def test_link_hook_refuses_a_position_that_never_settles():
    state = {"x": 0.0}

    def moving():
        state["x"] += 1.0
        return (state["x"], 0.0, 0.0)

    with pytest.raises(CalibrationError) as e:
        read_settled_position(moving, timeout_s=0.05, interval_s=0.001)
    assert e.value.code == "position_not_settled"
