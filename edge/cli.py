"""`edge` command line: one sub-command per module, imported only when used.

Each command module defines ``register(parser)`` (adds its arguments) and
``run(args) -> int`` (the exit status). Importing lazily keeps `edge plan`
free of the daemon's, the camera's and the trainer's imports.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# name -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "plan": ("edge.plan_cmd", "plan the five cuts of one frame bundle"),
    "synth": ("edge.synth.cmd", "write synthetic half-carcass frame bundles"),
    "eval-model": ("edge.segment.eval_cmd", "evaluate the segmentation model on fresh synthetic scenes or labelled bundles"),
    "finetune": ("edge.segment.finetune_cmd", "adapt the segmentation model to a plant from its labelled bundles (needs torch)"),
    "run": ("edge.cell.run_cmd", "run the cell daemon"),
    "simulate": ("edge.cell.simulate_cmd", "run the simulated cell end to end"),
    "calibrate": ("edge.calib.calibrate_cmd", "hand-eye calibration by point registration"),
    "accuracy": ("edge.calib.accuracy_cmd", "checkerboard 3D accuracy test in simulation"),
}

EXIT_USAGE = 2


def build_parser() -> tuple[argparse.ArgumentParser, dict[str, object]]:
    parser = argparse.ArgumentParser(prog="edge", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    wanted = sys.argv[1] if len(sys.argv) > 1 else None
    modules: dict[str, object] = {}
    for name, (module_name, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        # Only the command being run is imported; the others just list their help.
        if name == wanted:
            try:
                module = importlib.import_module(module_name)
            except ModuleNotFoundError as exc:
                if exc.name and module_name.startswith(exc.name):
                    parser.exit(EXIT_USAGE, f"edge {name}: not available in this build ({exc})\n")
                raise
            module.register(p)
            modules[name] = module
    return parser, modules


def main(argv: list[str] | None = None) -> int:
    if argv is not None:
        sys.argv = [sys.argv[0], *argv]
    parser, modules = build_parser()
    args = parser.parse_args(sys.argv[1:])
    if not args.command:
        parser.print_help()
        return EXIT_USAGE
    return int(modules[args.command].run(args))


if __name__ == "__main__":
    sys.exit(main())
