"""The simulated MCU's protocol core, driven directly (no pty): vectors and fault rules."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from firmware_protocol import codec as c
from firmware_protocol.axes import DEFAULT_AXES as A
from firmware_protocol.sim.core import NAK_REASON, McuCore, SimConfig

from .jobs import five_curves

VECTORS = json.loads((Path(c.__file__).parent / "vectors" / "frames.json").read_text())


def _core(**kw):
    log = []
    core = McuCore(SimConfig(boot_id="C0FFEE01", **kw), 0.0, log.append)
    return core, log


def _out(core):
    return [c.decode(f[:-1]).msg for f in core.take_output()]


def _send(core, seq, msg, now=0.0):
    core.on_line(c.encode(seq, msg)[:-1], now)


def _session(core):
    _send(core, 0, c.Hello(1, 9))
    _send(core, 0, c.Clear())
    out = _out(core)
    assert any(isinstance(m, c.Info) and m.nonce == 9 for m in out)
    assert core.state == "idle"


def test_boot_is_latched_in_fault_reset_and_announced():
    core, _ = _core()
    out = _out(core)
    assert out[0] == c.Boot("C0FFEE01")
    assert isinstance(out[1], c.Status) and (out[1].state, out[1].fault) == ("fault", "reset")
    _send(core, 1, c.JobBegin(1, 1))                  # no session yet: only a status comes back
    assert [type(m) for m in _out(core)] == [c.Status] and core.expected == 1


def test_host_vectors_are_taken_and_invalid_ones_counted_as_bad_lines():
    core, _ = _core()
    _session(core)
    for v in VECTORS["valid"]:
        if v["line"].startswith(">") and v["type"] in ("HB", "Q"):
            core.on_line(v["line"].encode(), 0.0)
            assert core.bad_streak == 0
    _out(core)
    bad = VECTORS["invalid"]
    assert 15 < len(bad) < 30
    for k, v in enumerate(bad):
        if k == 15:
            assert core.bad_streak == 15 and core.state == "idle"   # one short of a storm
            _send(core, 0, c.Heartbeat())                           # a good frame ends the streak
            assert _out(core) == [c.Ack(1, 32)]                     # (HB is answered within a session)
        core.on_line(v["line"].encode("latin-1"), 0.0)
        # one NAK per bad line; its reason tells a host bug (range, too_long) from noise (crc)
        assert _out(core) == [c.Nak(1, 32, NAK_REASON.get(v["reason"], "crc"))], v["name"]
    assert core.bad_streak == len(bad) - 15 and core.state == "idle"


@pytest.mark.parametrize("ex", VECTORS["exchanges"], ids=lambda e: e["name"])
def test_exchange_vectors(ex):
    """From boot, every host line of the vector gets exactly the MCU lines it lists."""
    core = McuCore(SimConfig(boot_id="C0FFEE01"), 0.0)
    boot, *steps = ex["steps"]
    assert [f.decode()[:-1] for f in core.take_output()] == boot["mcu"]
    for step in steps:
        if step["host"] is None:
            core.tick(step["at_s"])
        else:
            core.on_line(step["host"].encode("latin-1"), step["at_s"])
        assert [f.decode()[:-1] for f in core.take_output()] == step["mcu"], step


def test_overlong_lines_count_towards_the_storm():
    core, _ = _core()
    _session(core)
    for _ in range(15):
        core.on_line(b">1 SEG " + b"9" * 300, 0.0)
    assert core.state == "idle"
    core.on_line(b"x" * 201, 0.0)
    assert (core.state, core.fault) == ("fault", "checksum_storm")
    assert [m.reason for m in _out(core) if isinstance(m, c.Nak)].count("too_long") == 16


def test_checksum_storm_latches():
    core, _ = _core()
    _session(core)
    for _ in range(16):
        core.on_line(b">1 SEG garbage*0000", 0.0)
    assert (core.state, core.fault) == ("fault", "checksum_storm")


def test_a_storm_is_announced_once_and_outside_a_session_never():
    """§6: outside a session a bad line gets no answer; a storm latches and its STA goes out once (before: one
    STA per bad line after the sixteenth, each on top of its NAK, which is the storm the rule forbids)."""
    core, _ = _core()
    _out(core)                                       # the boot's own BOOT and STA
    answers = []
    for _ in range(40):
        core.on_line(b">1 SEG garbage*0000", 0.0)
        answers.append(len(core.take_output()))
    assert answers == [0] * 40 and (core.state, core.fault) == ("fault", "reset")  # latched before: reset stays
    core, _ = _core()
    _session(core)
    out = []
    for _ in range(40):
        core.on_line(b">1 SEG garbage*0000", 0.0)
        out.append([type(m).__name__ for m in _out(core)])
    assert (core.state, core.fault) == ("fault", "checksum_storm")
    assert out[15] == ["Status", "Nak"] and all(o == ["Nak"] for i, o in enumerate(out) if i != 15)


def test_the_acks_of_one_pass_are_merged_into_one():
    """§6 and §9: six frames and a heartbeat read in one pass earn one ACK (before: seven)."""
    core, _ = _core()
    _session(core)
    frames = _job_frames(3)
    lines = [c.encode(i + 1, m)[:-1] for i, m in enumerate(frames)] + [c.encode(0, c.Heartbeat())[:-1]]
    core.on_lines(lines, 0.0)
    acks = [m for m in _out(core) if isinstance(m, c.Ack)]
    assert len(acks) == 1 and acks[0].next_seq == len(frames) + 1
    core.on_line(c.encode(0, c.Heartbeat())[:-1], 0.0)  # a line alone in its pass still gets its own
    assert [type(m) for m in _out(core)] == [c.Ack]


def test_our_own_frames_looped_back_are_bad_lines():
    """A wiring fault that echoes the MCU's TX into its RX: NAKed in a session, and 16 latch the storm."""
    core, _ = _core()
    _session(core)
    echo = c.encode(5, c.Ack(4, 29))[:-1]
    for k in range(15):
        core.on_line(echo, 0.0)
    out = _out(core)
    assert sum(isinstance(m, c.Nak) and m.reason == "crc" for m in out) == 15  # before: no answer at all
    assert core.state == "idle"
    core.on_line(echo, 0.0)
    assert (core.state, core.fault) == ("fault", "checksum_storm")  # before: only at the next other bad line


def _job_frames(n_segs=3):
    x, y, z = A.to_counts((100.0, 100.0, 100.0))
    msgs = [c.JobBegin(5, 1), c.CurveBegin("G1", n_segs)]
    msgs += [c.Seg("G1", i, x + 200 * i, y, z, 40000, False) for i in range(n_segs)]
    return five_curves(msgs + [c.CurveEnd("G1"), c.JobEnd(5)])


def test_gap_is_nakked_held_and_filled_in_order():
    core, log = _core(time_scale=1000.0)
    _session(core)
    msgs = _job_frames()
    _send(core, 1, msgs[0])
    _send(core, 3, msgs[2])                            # 2 lost on the line
    out = _out(core)
    assert c.Nak(2, 30, "gap") in out                  # frame 3 holds a slot
    _send(core, 3, msgs[2])                            # a duplicate of the held one: no harm
    _send(core, 2, msgs[1])                            # the resend fills the gap
    assert core.expected == 4
    for seq, m in enumerate(msgs[3:], start=4):
        _send(core, seq, m)
    _send(core, 2, msgs[1])                            # a late duplicate: re-ACKed, never re-run
    assert isinstance(_out(core)[-1], c.Ack) and core.expected == len(msgs) + 1
    for t in range(1, 200):
        core.tick(t * 0.01)
    assert [(r["curve"], r["segment"]) for r in log] == [("G1", 0), ("G1", 1), ("G1", 2), ("G2", 0),
                                                          ("G3", 0), ("G4", 0), ("G5", 0)]
    assert core.done and core.state == "idle"


def test_buffer_overflow_is_a_fault_not_a_silent_loss():
    core, _ = _core(buffer_slots=8)
    _session(core)
    msgs = _job_frames(20)
    for seq, m in enumerate(msgs[:9], start=1):        # no tick: nothing executes, queue fills
        _send(core, seq, m)
    assert (core.state, core.fault) == ("fault", "buffer_overflow")


def test_out_of_limit_or_out_of_structure_frames_fault_before_moving():
    core, log = _core()
    _session(core)
    msgs = _job_frames()
    bad = c.Seg("G1", 0, A.x.max_counts + 1, 0, 0, 40000, True)
    for seq, m in enumerate([msgs[0], msgs[1], bad], start=1):
        _send(core, seq, m)
    assert (core.state, core.fault) == ("fault", "limit") and not log
    core, _ = _core()
    _session(core)
    for seq, m in enumerate([msgs[0], msgs[1], msgs[3]], start=1):   # index 1 before 0
        _send(core, seq, m)
    assert (core.state, core.fault) == ("fault", "protocol")


@pytest.mark.parametrize("after", [c.JobEnd(99), c.CurveBegin("G1", 1), c.CurveEnd("G5")])
def test_a_frame_after_the_running_jobs_end_latches_protocol(after):
    """PROTOCOL.md §5: once JEND is taken nothing more belongs to the job (a JEND of another id included);
    frames after a STOP are discarded, those after the job's own end are a host's bug."""
    core, log = _core()
    _session(core)
    msgs = _job_frames()
    for seq, m in enumerate(msgs + [after], start=1):  # no tick: the job is still running
        _send(core, seq, m)
    assert (core.state, core.fault) == ("fault", "protocol") and not log


def test_the_frames_of_a_stopped_job_still_on_the_wire_are_discarded():
    """PROTOCOL.md §8: after a STOP, until the next JOB, sequenced frames are ACKed and discarded, also
    the job's JEND and what follows it, and also while the axes still brake."""
    core, log = _core()
    _session(core)
    msgs = _job_frames(6)
    for seq, m in enumerate(msgs[:4], start=1):
        _send(core, seq, m)
    core.tick(0.05)  # moving
    _send(core, 0, c.Stop(), 0.05)
    for seq, m in enumerate(msgs[4:] + [c.CurveEnd("G5")], start=5):
        _send(core, seq, m, 0.05)
    assert core.state in ("running", "stopped") and core.fault is None  # braking, or at rest
    core.tick(1.0)
    assert (core.state, core.fault) == ("stopped", None) and core.expected == len(msgs) + 2


def test_a_hello_of_another_version_mid_job_latches_session_and_opens_none():
    core, _ = _core()
    _session(core)
    _send(core, 1, _job_frames()[0])
    _out(core)
    _send(core, 0, c.Hello(2, 10))
    info = [m for m in _out(core) if isinstance(m, c.Info)]
    assert (core.state, core.fault, core.session) == ("fault", "session", False)
    assert [(m.version, m.nonce) for m in info] == [(1, 10)]


def test_clear_unlocks_and_a_hello_mid_job_latches_session():
    core, _ = _core()
    _session(core)
    _send(core, 1, _job_frames()[0])
    assert core.state == "running"
    _send(core, 0, c.Hello(1, 10))
    assert (core.state, core.fault) == ("fault", "session")
    _send(core, 0, c.Clear())
    assert core.state == "idle" and core.fault is None


def _worked_example() -> list[tuple[str, str, str]]:
    """PROTOCOL.md §12 as (who, frame, comment) rows; the elided G3/G4 row as ('...', '', text)."""
    import re

    doc = (Path(c.__file__).parent / "PROTOCOL.md").read_text()
    block = doc.split("## 12. Worked example", 1)[1].split("```", 2)[1]
    rows = []
    for line in block.splitlines():
        m = re.match(r"^(host|mcu)\s+([<>]\d+ .*?\*[0-9A-F]{4})\s*(.*)$", line)
        if m:
            rows.append(m.groups())
        elif line.strip().startswith("..."):
            rows.append(("...", "", line.strip()))
    return rows


def test_the_worked_example_is_what_the_core_does():
    """Every MCU line of §12, in order, from the host lines of §12 (the lost one not delivered)."""
    rows = _worked_example()
    assert sum(r[0] == "host" for r in rows) > 10 and any(r[0] == "..." for r in rows)
    core, _ = _core()
    got = []

    def deliver(frame: str):
        core.on_line(frame.encode(), 0.0)

    for who, frame, comment in rows:
        if who == "host" and "lost on the line" not in comment:
            deliver(frame)
        elif who == "...":  # G3 and G4 as G2 is (one segment each, 2 mm further on)
            seq = 9
            for k, x in ((3, 291728), (4, 293728)):
                for msg in (c.CurveBegin(f"G{k}", 1), c.Seg(f"G{k}", 0, x, 194620, -4120, 40000, True),
                            c.CurveEnd(f"G{k}")):
                    deliver(c.encode(seq, msg)[:-1].decode())
                    seq += 1
            shown = [f.decode().rstrip("\n") for f in core.take_output()]
            assert [s.split(" ")[1:3] for s in shown] == [["ACK", str(n)] for n in range(10, 16)]
            continue
        got.extend(f.decode().rstrip("\n") for f in core.take_output())
    want = [frame for who, frame, _ in rows if who == "mcu"]
    assert got == want


def test_the_simulators_boot_id_option_takes_only_what_the_wire_carries():
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "firmware_protocol.sim", "--boot-id", "c0ffee01"],
                       capture_output=True, text=True, timeout=30)
    assert r.returncode == 2 and "8 upper-case hex digits" in r.stderr and "Traceback" not in r.stderr


def test_a_one_shot_fault_named_by_its_curve_fires_at_that_curves_middle():
    """``Gk`` for K: the middle segment of curve Gk by its CB count, whatever the job's other curves hold."""
    from firmware_protocol.job import job_from_curves
    from firmware_protocol.sim.replay import run_job

    curves = {g: [(100.0 + 10 * i + 300 * k, 200.0, 50.0) for i in range(4 + 3 * k)]
              for k, g in enumerate(("G1", "G2", "G3", "G4", "G5"))}
    job = job_from_curves(3, curves)
    counts = {cj.curve: len(cj.segments) for cj in job.curves}
    core = McuCore(SimConfig(boot_id="C0FFEE01", idle_at_segment="G3"), 0.0)
    with pytest.raises(RuntimeError, match="did not finish"):
        run_job(core, job)
    assert core.state == "idle" and core.executed == counts["G1"] + counts["G2"] + counts["G3"] // 2
