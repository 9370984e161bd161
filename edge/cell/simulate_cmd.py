"""`edge simulate --cycles N [--faults SPEC] [--seed S] [--json SUMMARY] [--out DIR] [--sources B ...]`: the simulated cell.

Runs the real daemon (`edge run`) against a simulated plant (Modbus TCP on
loopback), the simulated MCU on a pty and a camera serving bundles; prints a
summary table and writes the JSON summary. Overlays of every planned cycle
land beside the bundles in OUT/state/bundles/. See edge/cell/simulation.py
for the fault spec. Exit status 0 when every cycle ended (completed or
faulted and reset), 1 when the cell got stuck, broke a segment's exactly-once,
or a fault of the spec was never injected (no cycle reached its state, curve
or cycle number), 2 for a bad command line.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

from edge.files import output_file_refusal, write_json_atomic
from edge.config import CellConfig, ConfigError, EXIT_CONFIG, load_config, with_overrides

from .simulation import FaultSpec, Simulation, SpecError, summarize, vision_ms


def register(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    from . import simulation
    parser.epilog = simulation.__doc__.split("Fault spec", 1)[1].join(["Fault spec", ""])
    parser.add_argument("--cycles", type=int, default=3, help="cycles to run (start presses)")
    parser.add_argument("--faults", default="", help="comma-separated faults to inject (below)")
    parser.add_argument("--seed", type=int, default=0, help="seed for the serial noise")
    parser.add_argument("--json", dest="json_path", help="write the summary as JSON here")
    parser.add_argument("--out", help="folder for the journal, bundles, overlays and logs (default: a temp dir)")
    parser.add_argument("--config", help="base configuration (default: built-in defaults)")
    parser.add_argument("--sources", nargs="*",
                        help="bundle folders the camera serves (default: the spec samples, docs/samples/)")
    parser.add_argument("--segmenter", choices=("truth", "model"), default="truth",
                        help="plan from the bundles' truth masks (default) or the ONNX model")
    parser.add_argument("--time-scale", type=float, help="simulated time runs this many times faster")


def table(summary: dict, vision: list[float]) -> str:
    scale = summary["time_scale"]
    lines = [f"cycles requested {summary['cycles_requested']}, completed {summary['cycles_completed']}, "
             f"faulted {summary['cycles_faulted']}", "",
             f"wall-clock ms at time scale {scale:g}: the simulated MCU and plant ran {scale:g}x faster than real",
             f"(the cut and the push rod take about {scale:g}x as long on the machine; vision at real speed)",
             f"{'state':<16}{'median ms':>12}"]
    lines += [f"{s:<16}{v:>12.1f}" for s, v in summary["state_ms"].items()]
    if vision:
        vision = sorted(vision)
        lines.append(f"{'vision (capture to job sent)':<30} median {vision[len(vision) // 2]:.1f} ms")
    lines.append(f"segments sent {summary['segments_sent']}, executed {summary['segments_executed']}, "
                 f"duplicated {summary['segments_duplicated']}, "
                 f"missing from completed cycles {summary['segments_missing_in_completed_cycles']}, "
                 f"of jobs the journal never recorded {summary['segments_of_unjournalled_jobs']}")
    t, c = summary["tick_ms"], summary["tick_cpu_ms"]
    lines.append(f"tick_ms p50 {t['p50']:.1f}, p99 {t['p99']:.1f}, max {t['max']:.1f} over {t['ticks']} ticks "
                 f"(main thread's CPU: p50 {c['p50']:.1f}, p99 {c['p99']:.1f}, max {c['max']:.1f}); "
                 f"daemon_crashes {summary['daemon_crashes']}")
    if summary.get("faults_not_injected"):
        lines.append(f"NEVER INJECTED: {', '.join(summary['faults_not_injected'])}")
    for f in summary["faults"]:
        # a fault with no cycle (`"cycle": null` in the JSON) came while none ran, e.g. the MCU's boot latch
        where = "outside any cycle" if f["cycle"] is None else f"cycle {f['cycle']}"
        lines.append(f"fault: {where}: {f['code']}")
    return "\n".join(lines)


def _sources_refusal(args: argparse.Namespace, faults: FaultSpec) -> str | None:
    """Why a --sources bundle cannot be served, or None. Truth masks are needed to plan from them
    (--segmenter truth) and to place an MCU fault inside a curve (mcu-*@Gk)."""
    from edge.bundle import BundleError, read_bundle

    need_truth = args.segmenter == "truth" or bool(faults.at_curve)
    for k, src in enumerate(args.sources or ()):
        try:
            b = read_bundle(src)
        except BundleError as exc:
            return f"--sources {src}: not a bundle ({exc})"
        if need_truth and (k == 0 or args.segmenter == "truth") and not b.truth:
            why = "--segmenter truth plans from them" if args.segmenter == "truth" else "mcu-*@G faults are placed by it"
            return f"--sources {src}: has no truth/ masks, and {why}"
    return None


def run(args: argparse.Namespace) -> int:
    if args.cycles < 1:
        print("edge simulate: --cycles must be >= 1", file=sys.stderr)
        return 2
    try:
        base = load_config(args.config) if args.config else CellConfig()
    except ConfigError as exc:
        print(f"edge simulate: {exc.message}", file=sys.stderr)
        return EXIT_CONFIG
    try:
        if args.time_scale is not None:
            base = with_overrides(base, simulate={"time_scale": args.time_scale})
        faults = FaultSpec.parse(args.faults)
    except ConfigError as exc:  # the command line's --time-scale
        print(f"edge simulate: --time-scale: {exc.message}", file=sys.stderr)
        return 2
    except SpecError as exc:
        print(f"edge simulate: --faults {exc.message}", file=sys.stderr)
        return 2
    refusal = output_file_refusal(args.json_path, "--json") or _sources_refusal(args, faults)
    if refusal:  # before the cell is started: a bad argument found after the run loses the run
        print(f"edge simulate: {refusal}", file=sys.stderr)
        return 2
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="edge-simulate-"))
    if out.exists() and not out.is_dir():
        print(f"edge simulate: --out {out} is a file; name a folder", file=sys.stderr)
        return 2
    if out.is_dir() and any(out.iterdir()):
        # The summary reads the journal: a second run there would count the first one's cycles too.
        print(f"edge simulate: {out} already holds a run; remove it or pass another --out", file=sys.stderr)
        return 2
    sim = Simulation(base, out, faults, sources=args.sources, seed=args.seed, segmenter=args.segmenter)
    obs = sim.run(args.cycles)
    summary = summarize(sim, args.cycles)
    print(table(summary, vision_ms(sim)))
    print(f"journal, bundles, overlays and logs: {out}")
    if args.json_path:
        write_json_atomic(args.json_path, summary)
    if obs.stuck:
        print(f"edge simulate: {obs.stuck}", file=sys.stderr)
        return 1
    broken = exactly_once_broken(summary)
    if broken:
        print(f"edge simulate: {broken}", file=sys.stderr)
        return 1
    if summary["faults_not_injected"]:  # a run that tested nothing of what was asked is no pass
        print(f"edge simulate: never injected: {', '.join(summary['faults_not_injected'])} (no cycle got there: "
              "more --cycles, or another state)", file=sys.stderr)
        return 1
    return 0


def exactly_once_broken(summary: dict) -> str | None:
    """What the run broke of the cell's promise to the MCU, whatever faults it injected: every segment of a
    completed cycle run, none twice, none of a job the journal never recorded."""
    bad = [f"{summary[k]} {what}" for k, what in (
        ("segments_duplicated", "segments run twice"),
        ("segments_missing_in_completed_cycles", "segments of completed cycles never run"),
        ("segments_of_unjournalled_jobs", "segments of jobs the journal never recorded")) if summary[k]]
    return "; ".join(bad) or None
