"""Structured logs (structlog): JSON lines for journald, key=value on a terminal.

The standard library's loggers (pymodbus, firmware_protocol) are routed to
the same renderer, so journald gets one format.

``setup_logging(level, fmt, cell=name)`` once at start; then ``get_logger(__name__)``
everywhere. With ``cell``, every line carries it as ``cell``, so the logs of
several cells gathered in one place say which line each came from.
``fmt = "auto"`` picks JSON when stderr is not a terminal, which is the case
under systemd (journald stores one JSON object per line).

Logging never blocks its caller: a line is rendered where it is logged
(its values as they are then) and queued, and one writer thread writes it. A stderr nobody reads (a stalled journald, a pipe
left undrained) would otherwise stop the loop that watches the interlocks at
its next log line. When the queue is full the line is dropped and counted;
the next line that fits is preceded by a ``log_lines_dropped`` warning. A
library's message (pymodbus logs a garbage request in hex) is cut to 2 000 characters.
``flush_logs`` waits, boundedly, for what is queued (at exit, and in tests).
"""

from __future__ import annotations

import atexit
import logging
import logging.handlers
import queue
import sys
import time

import structlog

_LEVELS = {"debug": logging.DEBUG, "info": logging.INFO, "warning": logging.WARNING, "error": logging.ERROR}
LOG_QUEUE_LINES = 10_000  # about a minute of the busiest logging; beyond it lines are dropped, not waited for
FLUSH_AT_EXIT_S = 2.0
MAX_LIBRARY_CHARS = 2000


class _NonBlockingQueueHandler(logging.handlers.QueueHandler):
    """Renders the line in the caller's thread (its values as they are now, its traceback while it is being
    handled) and queues the text; never waits."""

    def __init__(self, q: queue.Queue):
        super().__init__(q)
        self.dropped = 0

    def prepare(self, record: logging.LogRecord) -> logging.LogRecord:
        if isinstance(record.msg, str):  # a library's: cut to MAX_LIBRARY_CHARS (pymodbus logs garbage in hex)
            text = record.getMessage()
            if len(text) > MAX_LIBRARY_CHARS:
                record.msg, record.args = f"{text[:MAX_LIBRARY_CHARS]}... ({len(text)} characters)", None
        return logging.makeLogRecord({"msg": self.format(record), "levelno": record.levelno})

    def enqueue(self, record: logging.LogRecord) -> None:
        try:
            if self.dropped:
                self.queue.put_nowait(self.prepare(_dropped_note(self.dropped)))
                self.dropped = 0
            self.queue.put_nowait(record)
        except queue.Full:
            self.dropped += 1

    def handleError(self, record: logging.LogRecord) -> None:
        self.dropped += 1  # the default prints to stderr: the very stream that may not be taking lines


class _LineWriter:
    """What the writer thread hands each rendered line to. Not a logging.Handler: logging.shutdown at exit
    takes every handler's lock, and one stuck in a write to a stream nobody reads would hang the exit."""

    def __init__(self, stream):
        self.stream = stream

    def handle(self, record: logging.LogRecord) -> None:
        try:
            self.stream.write(record.msg + "\n")
            self.stream.flush()
        except Exception:  # noqa: BLE001 - a closed or broken stream: the line is lost, the writer goes on
            pass


def _dropped_note(n: int) -> logging.LogRecord:
    return logging.LogRecord("edge.logs", logging.WARNING, __file__, 0,
                             "log_lines_dropped: %d lines dropped while the log output was not taking them",
                             (n,), None)


_writer: tuple[queue.Queue, logging.handlers.QueueListener] | None = None


def flush_logs(timeout_s: float = FLUSH_AT_EXIT_S) -> bool:
    """Wait until every queued line is written, at most ``timeout_s``; True if all were."""
    if _writer is None:
        return True
    q = _writer[0]
    end = time.monotonic() + timeout_s
    while q.unfinished_tasks and time.monotonic() < end:
        time.sleep(0.002)
    return not q.unfinished_tasks


def _stop_writer() -> None:
    """The writer thread ended once its queue is written (boundedly: its stream may be the blocked one)."""
    global _writer
    if _writer is None:
        return
    q, listener = _writer
    _writer = None
    flush_logs()
    try:
        q.put_nowait(listener._sentinel)
    except queue.Full:
        return  # the thread is a daemon: it dies with the process
    thread = listener._thread
    if thread is not None:
        thread.join(FLUSH_AT_EXIT_S)


atexit.register(_stop_writer)


def setup_logging(level: str = "info", fmt: str = "auto", stream=None, cell: str | None = None) -> None:
    global _writer
    stream = stream or sys.stderr
    if fmt == "auto":
        fmt = "console" if getattr(stream, "isatty", lambda: False)() else "json"
    renderer = (structlog.processors.JSONRenderer(sort_keys=False) if fmt == "json"
                else structlog.processors.KeyValueRenderer(key_order=["timestamp", "level", "event"], drop_missing=True))
    # One writer thread writes every line, structlog's and the standard library's (pymodbus, firmware_protocol's
    # link), each in one write: two writers on one stream could splice a long line with another thread's into
    # one that is no JSON. A library's traceback is rendered as structlog's are.
    shared = [structlog.stdlib.add_log_level, structlog.processors.TimeStamper(fmt="iso", utc=True)]
    if cell is not None:
        shared.append(_add_cell(cell))
    formatter = structlog.stdlib.ProcessorFormatter(
        processors=[structlog.stdlib.ProcessorFormatter.remove_processors_meta,
                    structlog.processors.format_exc_info, renderer],
        foreign_pre_chain=[structlog.stdlib.add_logger_name, *shared])
    _stop_writer()
    q: queue.Queue = queue.Queue(LOG_QUEUE_LINES)
    listener = logging.handlers.QueueListener(q, _LineWriter(stream), respect_handler_level=False)
    listener.start()
    _writer = (q, listener)
    handler = _NonBlockingQueueHandler(q)
    handler.setFormatter(formatter)
    root = logging.getLogger()
    root.handlers = [handler]
    root.setLevel(_LEVELS[level])
    for chatty in ("pymodbus", "transitions"):  # their info is per request / per callback
        logging.getLogger(chatty).setLevel(max(_LEVELS[level], logging.WARNING))
    structlog.configure(
        processors=[structlog.contextvars.merge_contextvars, *shared,
                    structlog.processors.format_exc_info,  # here, while the exception is being handled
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
