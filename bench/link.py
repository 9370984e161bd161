"""Link benchmark: five-curve job transfer time vs the line's physical limit, status round trip.

    .venv/bin/python bench/link.py [--repeats 3] [--queries 200]

Runs the simulated MCU on a real pty. A pty is not rate limited, so the
simulator models the UART explicitly: both directions paced at 115200 baud,
10 bits per byte (8N1). The MCU runs at --time-scale 1000 so that execution
never throttles the transfer (its 32-slot queue would otherwise). No USB
adapter latency is modelled: an FTDI adapter adds up to 16 ms per direction
by default (latency timer), set it to 1 ms for control work.

Baseline (same run): the raw byte time of the job's frames, each sent once,
at 115200 baud. Target: transfer <= 1.3x the raw byte time.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from firmware_protocol.codec import Query, Status, encode  # noqa: E402
from firmware_protocol.job import job_from_curves, job_messages  # noqa: E402
from firmware_protocol.link import McuLink  # noqa: E402
from firmware_protocol.sim import SimProcess  # noqa: E402
from firmware_protocol.axes import DEFAULT_AXES  # noqa: E402

BAUD = 115200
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


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--queries", type=int, default=200)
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
