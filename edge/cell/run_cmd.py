"""`edge run --config cell.toml`: the cell daemon (systemd runs it; see systemd/edge-cell.service).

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


def run(args: argparse.Namespace) -> int:
    try:
        cfg = load_config(args.config)
    except ConfigError as exc:
        print(f"edge run: bad configuration: {exc.message}", file=sys.stderr)
        return EXIT_CONFIG
    setup_logging(cfg.logging.level, cfg.logging.format, cell=cfg.cell.name)
    from edge.cell.daemon import run_cell
    return run_cell(cfg)
