"""`edge run --config cell.toml`: the cell daemon (systemd runs it; see systemd/edge-cell.service).

`--check` runs the daemon's install checks without starting it
(edge/cell/preflight.py: the configuration, the state directory, the journal,
the model and its hashes, the camera, the status port) and exits with the
status the daemon's start-up would: 0 when it would get past them, 78 for an
install-class error, 1 for one a retry may mend (a camera that does not open).
It writes nothing and reaches neither the MCU nor the I/O device.

Exit status: 0 after SIGTERM/SIGINT, 1 when the devices did not come up
(systemd restarts it), 78 for a bad configuration or another install-class
error (edge/cell/startup.py, docs/FAULTS.md; systemd does not restart it).
"""

from __future__ import annotations

import argparse
import sys

from edge.config import EXIT_CONFIG, ConfigError, load_config
from edge.logs import setup_logging


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", required=True, help="the cell's TOML configuration (see cell.toml)")
    parser.add_argument("--check", action="store_true",
                        help="run the install checks (configuration, state directory, journal, model and its hashes, "
                             "camera, status port), print what was checked and exit as start-up would: 0 fit to start, "
                             "78 an install error, 1 one a retry may mend; writes nothing, reaches neither the MCU nor "
                             "the I/O device")


def run(args: argparse.Namespace) -> int:
    try:
        cfg = load_config(args.config)
    except ConfigError as exc:
        print(f"edge run: bad configuration: {args.config}: {exc.message}", file=sys.stderr)
        return EXIT_CONFIG
    setup_logging(cfg.logging.level, cfg.logging.format, cell=cfg.cell.name)
    if args.check:
        return _check(cfg, args.config)
    from edge.cell.daemon import run_cell
    return run_cell(cfg)


def _check(cfg, path: str) -> int:
    from edge.cell.preflight import preflight
    from edge.cell.startup import EXIT_INSTALL, EXIT_OK, EXIT_STARTUP, INSTALL_CODES
    from edge.errors import EdgeError
    try:
        lines = preflight(cfg)
    except EdgeError as exc:
        print(f"edge run --check: {path}: {exc.code}: {exc.message}", file=sys.stderr)
        return EXIT_INSTALL if exc.code in INSTALL_CODES else EXIT_STARTUP
    except OSError as exc:  # as the daemon's start-up: not an install error, a retry may mend it
        print(f"edge run --check: {path}: {exc}", file=sys.stderr)
        return EXIT_STARTUP
    print(f"{path}: the configuration is valid")
    for line in lines:
        print(line)
    return EXIT_OK
