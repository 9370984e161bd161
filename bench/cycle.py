"""One cycle's time by state in the simulated cell; vision (capture to job sent) against the paper's 4.2 s.

    .venv/bin/python bench/cycle.py [--cycles 3] [--time-scale 4] [--segmenter truth|model]

Runs `edge simulate`'s machinery: the real daemon process, the plant's Modbus
TCP server on loopback, the simulated MCU on a pty (115200 baud), the sim
camera serving the 1280x720 spec samples. State times are wall-clock medians
over the completed cycles; the cut states run on the simulated MCU's scaled
time (``--time-scale``), the vision states in real time.

Vision = from entering ``capture`` to the job handed to the link: writing the
bundle (the camera's part beyond its depth frames, which this camera does not
wait for), masks, plan, motion job and its frames, and the journal's
write-ahead commit (the link's fresh session follows, in the cut's first
ticks). Baselines in the same run: the same steps called directly in this
process (no daemon, no journal, no link), and the source paper's 4.2 s.
Target: <= 500 ms at 1280x720 on 2 cores, beyond the 10 depth frames
themselves (333 ms at 30 fps, 667 ms in the 1 MP depth mode at 15 fps).

Whole cut = the sum of the cut_G1..G5 states times the time scale, in
simulated (machine) seconds, against the paper's 22.6 s. Baselines in the
same run, over the very jobs the cell ran (from its journal): the MCU's core
in-process with its queue always fed (no serial line; the floor for this
planner and these jobs) and every segment from rest to rest (the simulator's
earlier planner). The serial line is not scaled: above a time scale of about
4 it cannot deliver 2 mm segments as fast as the scaled MCU runs them, and
the cell's number then measures the line, not the machine.

Loop ticks: the daemon's tick durations (p50, p99, max over every tick of the
run, resets and job sends included) with the segmenter on 1 and on 2
onnxruntime intra-op threads, side by side, over the same cycles with the
ONNX model; the default (``segmenter.intra_op_threads``) should be the one
that keeps the 50 Hz loop within its 20 ms period while the segmenter meets
its <= 40 ms at 1280x720. ``--no-threads`` skips that part.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

from edge.bundle import read_bundle, write_bundle
from edge.cell.journal import Journal
from edge.cell.motion import plan_motion
from edge.cell.simulation import FaultSpec, Simulation, default_sources, summarize
from edge.config import CellConfig, with_overrides
from edge.planner import plan_bundle
from firmware_protocol.axes import DEFAULT_AXES
from firmware_protocol.job import CurveJob, MotionJob, Segment
from firmware_protocol.sim.core import McuCore, SimConfig
from firmware_protocol.sim.replay import rest_to_rest_s, run_job

PAPER_VISION_MS = 4200.0
TARGET_VISION_MS = 500.0
PAPER_CUT_S = 22.6
TICK_PERIOD_MS = 20.0
TARGET_SEGMENT_MS = 40.0


def _job(obj: dict) -> MotionJob:
    return MotionJob(obj["job_id"], tuple(CurveJob(c["curve"], tuple(Segment(*s) for s in c["segments"]))
                                          for c in obj["curves"]))


def mcu_alone_s(jobs: list[MotionJob]) -> dict[str, list[float]]:
    """Each job's machine time on the MCU core without the line, in the cell's order (positions carry over)."""
    cfg = SimConfig()
    core = McuCore(cfg, 0.0)
    out: dict[str, list[float]] = {"look-ahead": [], "rest to rest": [], "saw on at cut feed": [],
                                   "plunge + retract": [], "travel, saw off": []}
    for job in jobs:
        start = core.pos
        log = run_job(core, job)
        out["look-ahead"].append(log[-1]["t_s"])
        out["rest to rest"].append(rest_to_rest_s(job, DEFAULT_AXES, start, cfg.saw_spinup_s))
        segs = [s for c in job.curves for s in c.segments]
        split = dict.fromkeys(list(out)[2:], 0.0)
        t_prev, z_prev = 0.0, start[2]
        for seg, rec in zip(segs, log):   # the cell's cuts run level, its plunges and retracts in z
            kind = "travel, saw off" if not seg.saw_on else (
                "saw on at cut feed" if abs(seg.z_mm - z_prev) < 1e-6 else "plunge + retract")
            split[kind] += rec["t_s"] - t_prev
            t_prev, z_prev = rec["t_s"], seg.z_mm
        for k, v in split.items():
            out[k].append(v)
    return out


def direct_ms(sources: list[str], runs: int, segmenter: str = "truth") -> dict[str, float]:
    """The vision steps called in-process, with the masks the daemon used (the truth's, or the shipped model's
    at the cell's defaults): the floor the daemon's overhead is measured against."""
    out: dict[str, list[float]] = {"write bundle": [], "masks": [], "plan": [], "motion": []}
    motion = CellConfig().motion
    seg = None
    if segmenter == "model":
        from edge.segment import load_default
        seg = load_default()
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(runs):
            b = read_bundle(sources[i % len(sources)])
            t0 = time.perf_counter()
            write_bundle(b, Path(tmp) / f"b{i}")
            t1 = time.perf_counter()
            masks = (seg.segment_bundle(b) if seg is not None
                     else {k: b.truth[k] for k in ("body", "ribs", "spine")})
            t2 = time.perf_counter()
            plan = plan_bundle(b, masks)
            t3 = time.perf_counter()
            plan_motion(plan.curves_mm, motion, i + 1)
            t4 = time.perf_counter()
            for (k, v), dt in zip(out.items(), (t1 - t0, t2 - t1, t3 - t2, t4 - t3)):
                v.append(dt * 1000)
    return {k: statistics.median(v) for k, v in out.items()}


def run_cell(cfg: CellConfig, cycles: int, segmenter: str):
    """One simulated run: (summary, per-cycle timings, jobs) from its journal."""
    with tempfile.TemporaryDirectory() as tmp:
        sim = Simulation(cfg, Path(tmp) / "sim", FaultSpec(), segmenter=segmenter)
        obs = sim.run(cycles)
        summary = summarize(sim, cycles)
        j = Journal(sim.cfg.journal_path)
        timings = [json.loads(r["timing_json"]) for r in j.cycles() if r["timing_json"]]
        jobs = [_job(json.loads(r["job_json"])) for r in j.cycles() if r["job_json"]]
        j.close()
    return obs, summary, timings, jobs


def threads_table(cfg: CellConfig, cycles: int) -> None:
    default = CellConfig().segmenter.intra_op_threads
    rows = []
    for n in (1, 2):
        obs, summary, timings, _ = run_cell(with_overrides(cfg, segmenter={"intra_op_threads": n}), cycles, "model")
        seg = statistics.median(t["segment"] for t in timings) if timings else float("nan")
        rows.append((n, summary["tick_ms"], summary["tick_cpu_ms"], seg, summary["cycles_completed"], obs.stuck))
    print(f"\nloop ticks with the ONNX segmenter in the daemon ({cycles} cycles each, same scenes)")
    print("(wall = what the loop saw, CPU = the main thread's own work; wall - CPU is time waiting for the GIL "
          "or for a core)")
    print(f"{'threads':<9}{'wall p50':>9}{'p99':>7}{'max':>7}{'CPU p50':>9}{'p99':>7}{'max':>7}{'segment ms':>12}"
          f"{'cycles':>8}  {'p99 <= 20 ms':<13}{'segment <= 40 ms':<17}")
    for n, t, cpu, seg, done, stuck in rows:
        mark = " (default)" if n == default else ""
        print(f"{n:<9}{t['p50']:>9.1f}{t['p99']:>7.1f}{t['max']:>7.1f}{cpu['p50']:>9.1f}{cpu['p99']:>7.1f}"
              f"{cpu['max']:>7.1f}{seg:>12.1f}{done:>8}  {'yes' if t['p99'] <= TICK_PERIOD_MS else 'no':<13}"
              f"{'yes' if seg <= TARGET_SEGMENT_MS else 'no':<17}{mark}{'  stuck: ' + stuck if stuck else ''}")
    ok = [r[0] for r in rows if r[1]["p99"] <= TICK_PERIOD_MS and r[3] <= TARGET_SEGMENT_MS]
    print(f"threads meeting both (tick p99 within the period, segment within its target): {ok or 'none'}; "
          f"default {default}; load average now {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=3)
    ap.add_argument("--time-scale", type=float, default=4.0)
    ap.add_argument("--segmenter", choices=("truth", "model"), default="truth")
    ap.add_argument("--no-threads", action="store_true", help="skip the 1 vs 2 onnxruntime threads comparison")
    args = ap.parse_args()
    sources = default_sources()
    if not sources:
        raise SystemExit("bench/cycle.py: the spec samples (docs/samples/) are needed")
    cfg = with_overrides(CellConfig(), simulate={"time_scale": args.time_scale}, planner={"save_overlay": False})
    obs, summary, timings, jobs = run_cell(cfg, args.cycles, args.segmenter)
    if obs.stuck or not timings:
        raise SystemExit(f"bench/cycle.py: the simulated cell did not complete a cycle: {obs.stuck}")
    med = {k: statistics.median(t[k] for t in timings) for k in timings[0]}
    direct = direct_ms(sources, max(5, args.cycles), args.segmenter)

    print(f"simulated cell, {summary['cycles_completed']}/{args.cycles} cycles, time scale {args.time_scale}, "
          f"segmenter {args.segmenter}, 1280x720")
    print(f"\n{'state':<16}{'median ms':>12}")
    for state, ms in summary["state_ms"].items():
        print(f"{state:<16}{ms:>12.1f}")
    cut_ms = sum(v for k, v in summary["state_ms"].items() if k.startswith("cut_"))
    print(f"{'(cut, total)':<16}{cut_ms:>12.1f}   = {cut_ms * args.time_scale / 1000:.0f} s of machine time")

    cell_cut_s = cut_ms * args.time_scale / 1000
    alone = {k: statistics.median(v) for k, v in mcu_alone_s(jobs).items()}
    print(f"\n{'whole cut, machine time':<44}{'median s':>10}")
    print(f"{'cell (cut_G1..G5 x time scale)':<44}{cell_cut_s:>10.1f}")
    print(f"{'MCU alone, look-ahead (same jobs, no line)':<44}{alone['look-ahead']:>10.1f}")
    for k in ("saw on at cut feed", "plunge + retract", "travel, saw off"):
        print(f"{'  of which ' + k:<44}{alone[k]:>10.1f}")
    print(f"{'MCU alone, rest to rest (earlier simulator)':<44}{alone['rest to rest']:>10.1f}")
    print(f"{'paper (whole cut)':<44}{PAPER_CUT_S:>10.1f}")
    print(f"cell / paper = {cell_cut_s / PAPER_CUT_S:.1f}x; look-ahead saves "
          f"{alone['rest to rest'] - alone['look-ahead']:.0f} s per cycle over rest to rest")
    if cell_cut_s > 1.15 * alone["look-ahead"]:
        print(f"note: the cell is {cell_cut_s / alone['look-ahead']:.1f}x slower than the MCU alone: at time "
              f"scale {args.time_scale:g} the serial line, not the machine, sets the pace")

    capture_ms = summary["state_ms"].get("capture", float("nan"))
    vision = med["vision_total"]
    print(f"\n{'vision step':<34}{'daemon':>10}{'direct':>10}")
    print(f"{'capture (write the bundle)':<34}{capture_ms:>10.1f}{direct['write bundle']:>10.1f}")
    print(f"{'masks (' + args.segmenter + ')':<34}{med.get('segment', 0.0):>10.1f}{direct['masks']:>10.1f}")
    print(f"{'plan (planner + lift)':<34}{med.get('plan', 0.0):>10.1f}{direct['plan']:>10.1f}")
    print(f"{'motion job (daemon: + link frames)':<34}{med.get('motion', 0.0):>10.1f}{direct['motion']:>10.1f}")
    rest = vision - capture_ms - sum(med.get(k, 0.0) for k in ("segment", "plan", "motion"))
    print(f"{'journal commit + ticks':<34}{rest:>10.1f}{'':>10}")
    print(f"{'vision, capture to job sent':<34}{vision:>10.1f}"
          f"{sum(direct.values()):>10.1f}")
    print(f"\npaper: {PAPER_VISION_MS:.0f} ms; here {vision:.0f} ms = {PAPER_VISION_MS / vision:.1f}x faster; "
          f"target <= {TARGET_VISION_MS:.0f} ms: {'met' if vision <= TARGET_VISION_MS else 'NOT met'}"
          " (beyond the depth frames: +333 ms at 30 fps, +667 ms at 15 fps)")
    t = summary["tick_ms"]
    print(f"loop ticks (this run): p50 {t['p50']:.1f}, p99 {t['p99']:.1f}, max {t['max']:.1f} ms; "
          f"daemon_crashes {summary['daemon_crashes']}")
    if not args.no_threads:
        threads_table(cfg, args.cycles)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
