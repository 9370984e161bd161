"""Regenerate firmware_protocol/vectors/frames.json (a dev tool, not a test).

    .venv/bin/python tests/protocol/gen_vectors.py

Review the diff by hand: the vectors pin the wire format, so a change here is
a protocol change (bump PROTOCOL_VERSION).
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

from firmware_protocol import codec as c
from firmware_protocol.axes import DEFAULT_AXES

OUT = Path(__file__).resolve().parents[2] / "firmware_protocol" / "vectors" / "frames.json"

VALID = [
    ("hello", 0, c.Hello(1, 3)),
    ("query", 0, c.Query(4711)),
    ("heartbeat", 0, c.Heartbeat()),
    ("stop", 0, c.Stop()),
    ("clear", 0, c.Clear()),
    ("job_begin", 1, c.JobBegin(7, 5)),
    ("curve_begin", 2, c.CurveBegin("G1", 42)),
    ("segment_saw_off", 3, c.Seg("G1", 0, 285728, 194620, 16000, 150000, False)),
    ("segment_negative_z", 4, c.Seg("G1", 1, 285728, 194620, -4400, 20000, True)),
    ("segment_at_ring_end", 65535, c.Seg("G5", 40, 0, 0, 0, 1, True)),
    ("curve_end", 1, c.CurveEnd("G1")),
    ("job_end", 9, c.JobEnd(7)),
    ("info", 5, c.Info(1, 3, 32, 1000, 100, "C0FFEE01", **DEFAULT_AXES.info_fields())),
    ("ack", 6, c.Ack(4, 29)),
    ("nak_gap", 7, c.Nak(3, 29, "gap")),
    ("nak_crc", 8, c.Nak(3, 32, "crc")),
    ("status_running", 9, c.Status("running", "C0FFEE01", 7, "G2", 12, 285728, 194620, -4400,
                                    True, None, 120, 14, 40, False, 0)),
    ("status_fault_idle", 10, c.Status("fault", "C0FFEE01", 0, None, None, 0, 0, 0, False,
                                        "watchdog", 1, 32, 0, False, 4711)),
    ("boot", 0, c.Boot("0BADF00D")),
]

INVALID = [
    ("crc_off_by_one", b">0 HB*%04X" % ((c.crc16(b">0 HB") + 1) & 0xFFFF), "crc"),
    ("crc_lower_case_hex", b">0 STOP*" + (b"%04x" % c.crc16(b">0 STOP")), "syntax"),
    ("no_crc", b">0 HB", "syntax"),
    ("two_stars", b">0 HB*1*" + b"%04X" % c.crc16(b">0 HB*1"), "syntax"),
    ("double_space", None, "syntax"),
    ("leading_zero_seq", None, "syntax"),
    ("leading_zero_field", None, "field"),
    ("minus_zero", None, "field"),
    ("mcu_type_from_host", None, "type"),
    ("sequenced_type_with_seq_0", None, "syntax"),
    ("oob_type_with_seq", None, "syntax"),
    ("unknown_type", None, "type"),
    ("missing_field", None, "field"),
    ("bool_is_2", None, "field"),
    ("seq_above_ring", None, "syntax"),
    ("non_ascii", None, "syntax"),
]

BODIES = {
    "double_space": b">3 SEG G1  0 1 2 3 4 1",
    "leading_zero_seq": b">03 SEG G1 0 1 2 3 4 1",
    "leading_zero_field": b">3 SEG G1 0 01 2 3 4 1",
    "minus_zero": b">3 SEG G1 0 -0 2 3 4 1",
    "mcu_type_from_host": b">3 ACK 4 29",
    "sequenced_type_with_seq_0": b">0 SEG G1 0 1 2 3 4 1",
    "oob_type_with_seq": b">5 STOP",
    "unknown_type": b">0 JUMP",
    "missing_field": b">3 SEG G1 0 1 2 3 4",
    "bool_is_2": b">3 SEG G1 0 1 2 3 4 2",
    "seq_above_ring": b">65536 SEG G1 0 1 2 3 4 1",
    "non_ascii": b">0 Q 4\xc37",
}


def main() -> None:
    valid = []
    for name, seq, msg in VALID:
        valid.append({"name": name, "line": c.encode(seq, msg).decode().rstrip("\n"),
                      "seq": seq, "type": msg.TYPE, "fields": asdict(msg)})
    invalid = []
    for name, line, reason in INVALID:
        if line is None:
            body = BODIES[name]
            line = body + b"*%04X" % c.crc16(body)   # a correct CRC: the grammar must catch it
        invalid.append({"name": name, "line": line.decode("latin-1"), "reason": reason})
    doc = {
        "about": "Frames of PROTOCOL.md v1. 'line' is without its trailing newline; "
                 "invalid lines are latin-1 decoded bytes and must be rejected with 'reason'.",
        "crc_check": {"input": "123456789", "crc16_ccitt_false": "29B1"},
        "valid": valid,
        "invalid": invalid,
    }
    OUT.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {OUT} ({len(valid)} valid, {len(invalid)} invalid)")


if __name__ == "__main__":
    main()
