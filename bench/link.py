"""Link benchmark: five-curve job transfer time vs the line's physical limit, noisy-line cycles
at the demo's settings against the clean line, status round trip.

    .venv/bin/python bench/link.py [--repeats 3] [--queries 200] [--cycles 2] [--seeds 1 2 3]

Runs the simulated MCU on a real pty. A pty is not rate limited, so the
simulator models the UART explicitly: both directions paced at 115200 baud,
10 bits per byte (8N1). The MCU runs at --time-scale 1000 so that execution
never throttles the transfer (its 32-slot queue would otherwise). No USB
adapter latency is modelled: an FTDI adapter adds up to 16 ms per direction
by default (latency timer), set it to 1 ms for control work.

Baseline (same run): the raw byte time of the job's frames, each sent once,
at 115200 baud. Target: transfer <= 1.3x the raw byte time.

Noisy line: the same job, ``--cycles`` times per seed, at 115200 baud and the
demo's time scale (4), where the MCU's queue is full for most of a job, with
1 % of bytes corrupted and 1 % of frames dropped in both directions; the clean
line at the same settings is the baseline. Target: every cycle completes and
every segment is executed exactly once, in order (the simulated MCU's
execution log).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from firmware_protocol.codec import Query, Status, encode  # noqa: E402
from firmware_protocol.job import job_from_curves, job_messages  # noqa: E402
from firmware_protocol.link import McuLink  # noqa: E402
from firmware_protocol.errors import McuError  # noqa: E402
from firmware_protocol.sim import SimProcess, read_exec_log  # noqa: E402
from firmware_protocol.axes import DEFAULT_AXES  # noqa: E402

BAUD = 115200
DEMO_TIME_SCALE = 4.0      # `make demo`'s (cell.toml's [simulate] time_scale default)
SAMPLE = REPO / "docs" / "samples" / "sample_1" / "expected.json"


def five_curve_job():
    if SAMPLE.exists():
        plan = json.loads(SAMPLE.read_text())
        curves = {name: c["base_mm"] for name, c in sorted(plan["curves"].items())}
        source = f"curves of {SAMPLE.parent.name}/expected.json"
    else:
        curves = {f"G{k}": [(1300 + 150 * k + 2 * i, 700 + i, 40.0) for i in range(150)] for k in range(1, 6)}
        source = "synthetic curves (spec samples not found)"
    return job_from_curves(1, curves), source


def transfer(url: str, job) -> tuple[float, dict]:
    link = McuLink(url, BAUD)
    link.open()
    link.clear_fault()
    t0 = time.monotonic()
    link.start_job(job)
    while link.poll(0.001).segments_acked < job.n_segments:
        if time.monotonic() - t0 > 120:
            raise RuntimeError("transfer did not finish")
    elapsed = time.monotonic() - t0
    while not link.poll(0.01).job_done:
        pass
    counters = dict(link.counters)
    link.close()
    return elapsed, counters


def noisy_cycles(job, cycles: int, seed: int | None, exec_log: Path) -> dict:
    """``cycles`` jobs at the demo's time scale; a faulted job is cleared and the next one sent."""
    noise = [] if seed is None else ["--seed", str(seed), "--corrupt", "0.01", "--drop", "0.01"]
    completed, times, faults = 0, [], []
    sim = SimProcess(["--time-scale", str(DEMO_TIME_SCALE), "--baud", str(BAUD), *noise], exec_log=exec_log)
    with sim:
        link = McuLink(sim.path, BAUD)
        link.open()
        link.clear_fault()
        for k in range(cycles):
            cycle = type(job)(k + 1, job.curves)
            t0 = time.monotonic()
            try:
                link.start_job(cycle)
                while not link.poll(0.01).job_done:
                    if time.monotonic() - t0 > 600:
                        raise RuntimeError("cycle did not finish")
                completed += 1
                times.append(time.monotonic() - t0)
            except McuError as err:           # what the cell would do: STOP, then the operator's reset
                faults.append(err.code)
                link.stop()
                end = time.monotonic() + 5
                while link.poll(0.05).state == "running" and time.monotonic() < end:
                    pass
                link.clear_fault()
        counters = dict(link.counters)
        link.close()
    if faults:
        print(f"seed {seed}: faults {faults}; simulated MCU's stderr (tail):\n{sim.stderr[-1500:]}",
              file=sys.stderr)
    order = [(c.curve, i) for c in job.curves for i in range(len(c.segments))]
    log = read_exec_log(exec_log)
    exactly_once = sum([(r["curve"], r["segment"]) for r in log if r["job_id"] == k + 1] == order
                       for k in range(cycles))
    return {"completed": completed, "exactly_once": exactly_once, "faults": faults,
            "time_s": statistics.median(times) if times else float("nan"), **counters}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--queries", type=int, default=200)
    ap.add_argument("--cycles", type=int, default=2, help="noisy-line jobs per seed")
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3], help="noise seeds")
    args = ap.parse_args()

    job, source = five_curve_job()
    frames = [encode(i + 1, m) for i, m in enumerate(job_messages(job, DEFAULT_AXES))]
    raw_bytes = sum(len(f) for f in frames)
    raw_s = raw_bytes * 10 / BAUD
    print(f"job: {source}: {len(job.curves)} curves, {job.n_segments} segments, "
          f"{len(frames)} frames, {raw_bytes} bytes")
    print(f"line: {BAUD} baud 8N1 modelled by the simulator on a pty; no USB latency\n")

    rows = []
    with SimProcess(["--time-scale", "1000", "--baud", str(BAUD), "--seed", "1"]) as sim:
        times = []
        for _ in range(args.repeats):
            t, counters = transfer(sim.path, job)
            times.append(t)
        rows.append(("clean line", statistics.median(times), counters))
    with SimProcess(["--time-scale", "1000", "--baud", str(BAUD), "--seed", "2",
                     "--corrupt", "0.01", "--drop", "0.01"]) as sim:
        t, counters = transfer(sim.path, job)
        rows.append(("1% bytes corrupted + 1% frames dropped, both ways (1 run)", t, counters))

    print(f"{'transfer of the five-curve job':58s} {'time s':>8s} {'x raw':>7s} {'bytes sent':>11s} {'resent':>7s}")
    print(f"{'raw byte time at 115200 (baseline)':58s} {raw_s:8.3f} {1.0:7.2f} {raw_bytes:11d} {0:7d}")
    for name, t, counters in rows:
        print(f"{name:58s} {t:8.3f} {t / raw_s:7.2f} {counters.get('bytes_sent', 0):11d} "
              f"{counters.get('frames_resent', 0):7d}")
    ratio = rows[0][1] / raw_s
    print(f"target: clean-line transfer <= 1.30x raw: {'met' if ratio <= 1.3 else 'NOT met'} ({ratio:.2f}x)\n")

    with tempfile.TemporaryDirectory() as tmp:
        runs = [("clean (baseline)", noisy_cycles(job, args.cycles, None, Path(tmp) / "clean.jsonl"))]
        runs += [(f"seed {seed}", noisy_cycles(job, args.cycles, seed, Path(tmp) / f"s{seed}.jsonl"))
                 for seed in args.seeds]
    print(f"noisy line: {args.cycles} cycles of the job at {BAUD} baud, time scale {DEMO_TIME_SCALE:g}, "
          "1% bytes corrupted + 1% frames dropped, both ways")
    print(f"{'':24s}" + "".join(f"{name:>18s}" for name, _ in runs))
    rows_out = [("cycles completed", lambda r: f"{r['completed']}/{args.cycles}"),
                ("segments exactly once", lambda r: f"{r['exactly_once']}/{args.cycles} cycles"),
                ("faults", lambda r: ",".join(r["faults"]) or "-"),
                ("frames resent", lambda r: str(r.get("frames_resent", 0))),
                ("NAKs received", lambda r: str(r.get("naks", 0))),
                ("ACK time-outs", lambda r: str(r.get("ack_timeouts", 0))),
                ("bytes sent / cycle", lambda r: str(r.get("bytes_sent", 0) // max(1, args.cycles))),
                ("median cycle s", lambda r: f"{r['time_s']:.2f}")]
    for label, fmt in rows_out:
        print(f"{label:24s}" + "".join(f"{fmt(r):>18s}" for _, r in runs))
    ok = all(r["completed"] == r["exactly_once"] == args.cycles for _, r in runs)
    print(f"target: every cycle completes, every segment exactly once, in order: "
          f"{'met' if ok else 'NOT met'}\n")

    with SimProcess(["--baud", str(BAUD)]) as sim:
        link = McuLink(sim.path, BAUD)
        link.open()
        rtts = []
        for _ in range(args.queries):
            t0 = time.perf_counter()
            link.query_status()
            rtts.append((time.perf_counter() - t0) * 1000)
        link.close()
    q_bytes = len(encode(0, Query(12)))
    sta_bytes = len(encode(99, Status("idle", "C0FFEE01", 0, None, None, 0, 0, 80000, False, None,
                                      1, 32, 0, False, 12)))
    floor_ms = (q_bytes + sta_bytes) * 10 / BAUD * 1000
    rtts.sort()
    p99 = rtts[min(len(rtts) - 1, int(0.99 * len(rtts)))]
    print(f"{'status round trip (Q -> STA), ' + str(args.queries) + ' queries':58s} {'median ms':>10s} {'p99 ms':>8s}")
    print(f"{'wire time of Q + STA at 115200 (physical floor)':58s} {floor_ms:10.2f} {floor_ms:8.2f}")
    print(f"{'measured':58s} {statistics.median(rtts):10.2f} {p99:8.2f}")
    print("(add up to 2 x 16 ms with an FTDI adapter at its default latency timer)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
