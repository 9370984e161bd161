"""Structured logs (structlog): JSON lines for journald, key=value on a terminal.

The standard library's loggers (pymodbus, firmware_protocol) are routed to
the same renderer, so journald gets one format.

``setup_logging(level, fmt, cell=name)`` once at start; then ``get_logger(__name__)``
everywhere. With ``cell``, every line carries it as ``cell``, so the logs of
several cells gathered in one place say which line each came from. ``fmt = "auto"`` picks JSON when stderr is not a terminal, which
is the case under systemd (journald stores one JSON object per line).
"""

from __future__ import annotations

import logging
import sys

import structlog

_LEVELS = {"debug": logging.DEBUG, "info": logging.INFO, "warning": logging.WARNING, "error": logging.ERROR}


def setup_logging(level: str = "info", fmt: str = "auto", stream=None, cell: str | None = None) -> None:
    stream = stream or sys.stderr
    if fmt == "auto":
        fmt = "console" if getattr(stream, "isatty", lambda: False)() else "json"
    renderer = (structlog.processors.JSONRenderer(sort_keys=False) if fmt == "json"
                else structlog.processors.KeyValueRenderer(key_order=["timestamp", "level", "event"], drop_missing=True))
    # One handler writes every line, structlog's and the standard library's (pymodbus, firmware_protocol's
    # link), each in one write under its lock: two writers on one stream could splice a long line with
    # another thread's into one that is no JSON. A library's traceback is rendered as structlog's are.
    shared = [structlog.stdlib.add_log_level, structlog.processors.TimeStamper(fmt="iso", utc=True)]
    if cell is not None:
        shared.append(_add_cell(cell))
    handler = logging.StreamHandler(stream)
    handler.setFormatter(structlog.stdlib.ProcessorFormatter(
        processors=[structlog.stdlib.ProcessorFormatter.remove_processors_meta,
                    structlog.processors.format_exc_info, renderer],
        foreign_pre_chain=[structlog.stdlib.add_logger_name, *shared]))
    root = logging.getLogger()
    root.handlers = [handler]
    root.setLevel(_LEVELS[level])
    for chatty in ("pymodbus", "transitions"):  # their info is per request / per callback
        logging.getLogger(chatty).setLevel(max(_LEVELS[level], logging.WARNING))
    structlog.configure(
        processors=[structlog.contextvars.merge_contextvars, *shared,
                    structlog.stdlib.ProcessorFormatter.wrap_for_formatter],
        wrapper_class=structlog.make_filtering_bound_logger(_LEVELS[level]),
        logger_factory=structlog.stdlib.LoggerFactory(),
        cache_logger_on_first_use=False,
    )


def _add_cell(name: str):
    def add(_logger, _method, event: dict) -> dict:
        event.setdefault("cell", name)
        return event
    return add


def get_logger(name: str | None = None, **bound):
    log = structlog.get_logger(name)
    return log.bind(**bound) if bound else log
