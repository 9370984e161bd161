"""The codec: round trip, corruption and truncation detection, vectors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_protocol import codec as c

from .strategies import frames

VECTORS = json.loads((Path(c.__file__).parent / "vectors" / "frames.json").read_text())


def _accepted(stream: bytes) -> list[c.Frame]:
    return [f for f in c.decode_stream(c.LineSplitter(), stream) if isinstance(f, c.Frame)]


@given(frames())
def test_decode_inverts_encode(frame):
    line = c.encode(frame.seq, frame.msg)
    assert line.endswith(b"\n") and line.count(b"\n") == 1
    assert c.decode(line[:-1]) == frame


@given(frames(), st.data())
def test_every_single_byte_substitution_is_detected(frame, data):
    line = c.encode(frame.seq, frame.msg)
    pos = data.draw(st.integers(0, len(line) - 1), label="pos")
    new = data.draw(st.integers(0, 255).filter(lambda b: b != line[pos]), label="byte")
    bad = line[:pos] + bytes([new]) + line[pos + 1:]
    # Through the real stream splitter, followed by a good frame: the corrupted
    # frame never decodes; the next one may be lost (merged line) but never altered.
    follow = c.Frame(0, c.Stop() if frame.msg == c.Heartbeat() else c.Heartbeat())
    got = _accepted(bad + c.encode(follow.seq, follow.msg))
    assert all(g == follow for g in got), got
    if pos < len(line) - 1 and new != ord("\n"):
        with pytest.raises(c.FrameError):
            c.decode(bad[:-1])


@given(frames(), st.data())
@settings(max_examples=60)
def test_every_truncation_is_detected(frame, data):
    line = c.encode(frame.seq, frame.msg)[:-1]
    for k in range(len(line)):
        with pytest.raises(c.FrameError):
            c.decode(line[:k])           # tail lost
        with pytest.raises(c.FrameError):
            c.decode(line[k + 1:])       # head lost
    # in a stream: a frame cut short and run into the next one, or missing its head
    k = data.draw(st.integers(1, len(line)), label="cut")
    other = c.encode(0, c.Stop())
    assert _accepted(line[:k] + other) == []   # the merged line is rejected whole
    assert _accepted(other + line[k:] + b"\n") == [c.Frame(0, c.Stop())]


@pytest.mark.parametrize("name", ["segment_negative_z", "status_running", "stop", "info"])
def test_exhaustive_single_byte_corruption_of_vectors(name):
    line = next(v for v in VECTORS["valid"] if v["name"] == name)["line"].encode()
    for pos in range(len(line)):
        for b in range(256):
            if b in (line[pos], ord("\n")):
                continue
            with pytest.raises(c.FrameError):
                c.decode(line[:pos] + bytes([b]) + line[pos + 1:])


def test_vectors_file_is_what_the_generator_writes():
    from .gen_vectors import build
    assert build() == VECTORS, "run tests/protocol/gen_vectors.py and review the diff"


def test_crc_check_value():
    check = VECTORS["crc_check"]
    assert "%04X" % c.crc16(check["input"].encode()) == check["crc16_ccitt_false"]


@pytest.mark.parametrize("vec", VECTORS["valid"], ids=lambda v: v["name"])
def test_valid_vectors(vec):
    frame = c.decode(vec["line"].encode())
    assert frame.seq == vec["seq"] and frame.msg.TYPE == vec["type"]
    assert frame.msg == c.MESSAGE_TYPES[vec["type"]](**vec["fields"])
    assert c.encode(frame.seq, frame.msg) == vec["line"].encode() + b"\n"


@pytest.mark.parametrize("vec", VECTORS["invalid"], ids=lambda v: v["name"])
def test_invalid_vectors(vec):
    with pytest.raises(c.FrameError) as err:
        c.decode(vec["line"].encode("latin-1"))
    assert err.value.reason == vec["reason"]


# the NAK an MCU answers a bad line with, by the codec's reason (PROTOCOL.md §6)
NAK_FOR = {"range": "range", "length": "too_long"}


@pytest.mark.parametrize("ex", VECTORS["exchanges"], ids=lambda e: e["name"])
def test_exchange_vectors_decode(ex):
    """Every MCU line re-encodes to itself; a host line decodes, or fails for the NAK's reason."""
    for step in ex["steps"]:
        replies = [c.decode(m.encode()) for m in step["mcu"]]
        for line, frame in zip(step["mcu"], replies):
            assert frame.msg.DIR == c.MCU and c.encode(frame.seq, frame.msg) == line.encode() + b"\n"
        if step["host"] is None:
            continue
        naks = [f.msg.reason for f in replies if isinstance(f.msg, c.Nak)]
        try:
            frame = c.decode(step["host"].encode("latin-1"))
        except c.FrameError as err:
            assert naks == [NAK_FOR.get(err.reason, "crc")], step
        else:
            assert c.encode(frame.seq, frame.msg)[:-1] == step["host"].encode() and not naks


def test_encode_refuses_bad_messages():
    with pytest.raises(ValueError):
        c.encode(0, c.Seg("G1", 0, 1, 2, 3, 4, True))      # sequenced type needs seq >= 1
    with pytest.raises(ValueError):
        c.encode(3, c.Stop())                               # out-of-band type needs seq 0
    with pytest.raises(ValueError):
        c.encode(1, c.Seg("G 1", 0, 1, 2, 3, 4, True))
    with pytest.raises(ValueError):
        c.encode(1, c.Seg("G1", 0, 2**31, 2, 3, 4, True))
    with pytest.raises(ValueError):
        c.encode(1, c.Seg("G1", 0, 1.5, 2, 3, 4, True))
    with pytest.raises(ValueError):
        c.encode(0, c.Query(0))                             # token 0 means "unsolicited"
    with pytest.raises(ValueError):
        c.encode(0, c.Hello(1, c.INT_MAX + 1))


def test_sequence_ring():
    assert c.seq_add(65535, 1) == 1 and c.seq_add(1, 65534) == 65535
    assert c.seq_diff(1, 65535) == 1 and c.seq_diff(5, 5) == 0
    assert c.seq_diff(65535, 1) == 65534


def test_splitter_drops_overlong_noise_whole_and_reports_it_once():
    sp = c.LineSplitter()
    good = c.encode(0, c.Heartbeat())
    out = list(c.decode_stream(sp, b"x" * 500))
    out += list(c.decode_stream(sp, b"yyy" + good[:-1]))
    assert out == []                                   # nothing until its newline
    out += list(c.decode_stream(sp, b"\n" + good))
    (err, frame) = out
    assert isinstance(err, c.FrameError) and err.reason == "length"
    assert frame == c.Frame(0, c.Heartbeat())          # the good frame after it is intact
    assert list(c.decode_stream(sp, b"z" * c.MAX_LINE + b"\n")) != []   # 200 bytes: not too long
    assert [e.reason for e in c.decode_stream(sp, b"z" * c.MAX_LINE + b"\n")] == ["syntax"]
