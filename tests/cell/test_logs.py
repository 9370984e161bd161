"""Logs: JSON lines when not a terminal (journald), key=value on a terminal, stdlib loggers included."""

from __future__ import annotations

import io
import json
import logging

from edge.logs import flush_logs, get_logger, setup_logging


class Tty(io.StringIO):
    def isatty(self):
        return True


def test_json_lines_when_not_a_tty():
    out = io.StringIO()
    setup_logging("info", "auto", stream=out)
    get_logger("t").info("fault", code="estop", cycle=3)
    get_logger("t").debug("hidden")
    logging.getLogger("firmware_protocol.link").warning("port %s gone", "/dev/pts/9")
    lines = [json.loads(line) for line in (flush_logs() and out.getvalue()).splitlines()]
    assert lines[0]["event"] == "fault" and lines[0]["code"] == "estop" and lines[0]["level"] == "info"
    assert "timestamp" in lines[0] and len(lines) == 2
    assert lines[1]["event"] == "port /dev/pts/9 gone" and lines[1]["level"] == "warning"


def test_every_line_names_the_cell_when_given():
    """cell.name is what tells the lines of several cells apart where their logs are gathered."""
    out = io.StringIO()
    setup_logging("info", "json", stream=out, cell="line-3")
    get_logger("t").info("state", state="idle")
    logging.getLogger("pymodbus").warning("connection lost")
    lines = [json.loads(line) for line in (flush_logs() and out.getvalue()).splitlines()]
    assert [line["cell"] for line in lines] == ["line-3", "line-3"]


def test_key_value_on_a_terminal():
    out = Tty()
    setup_logging("debug", "auto", stream=out)
    get_logger("t").info("state", state="cut_G2")
    line = (flush_logs() and out.getvalue()).strip()
    assert "event='state'" in line and "state='cut_G2'" in line and not line.startswith("{")


def test_a_librarys_traceback_is_in_its_line():
    """firmware_protocol logs 'STOP failed' with the exception: the traceback must reach journald."""
    out = io.StringIO()
    setup_logging("info", "json", stream=out)
    try:
        raise OSError(5, "Input/output error")
    except OSError:
        logging.getLogger("firmware_protocol.link").exception("STOP failed on %s", "/dev/ttyACM0")
    line = json.loads((flush_logs() and out.getvalue()).splitlines()[-1])
    assert "Traceback" in line["exception"] and "Input/output error" in line["exception"]  # before: a tuple's repr


def test_long_lines_from_two_threads_stay_whole_json_lines(tmp_path):
    """structlog and a library's logger writing at once: never one spliced line (before: 14 in 6 000)."""
    import threading

    path = tmp_path / "log.jsonl"
    with open(path, "w", buffering=1) as f:  # line-buffered, as stderr is
        setup_logging("info", "json", stream=f)
        big = {str(k): k for k in range(1500)}  # a line of ~19 KB, over the text layer's 8 KiB chunk

        def ours():
            for i in range(600):
                get_logger("t").info("tick", i=i, bins=big)

        def theirs():
            for i in range(600):
                logging.getLogger("pymodbus.client").warning("modbus %d", i)

        threads = [threading.Thread(target=ours), threading.Thread(target=theirs)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert flush_logs()
    lines = path.read_text().splitlines()
    assert len(lines) == 1200 and all(json.loads(line) for line in lines)


def test_a_log_output_nobody_takes_never_blocks_the_caller(monkeypatch):
    """A stderr nobody reads (a stalled journald, a pipe left undrained): the loop that watches the interlocks
    logs on, at once, and what did not fit is counted (before: its next line blocked it, an e-stop unseen
    for 11 s until someone drained the pipe)."""
    import threading
    import time

    from edge import logs

    class Stuck(io.StringIO):
        def __init__(self):
            super().__init__()
            self.taking = threading.Event()

        def write(self, s):
            self.taking.wait()
            return super().write(s)

    monkeypatch.setattr(logs, "LOG_QUEUE_LINES", 50)
    out = Stuck()
    setup_logging("info", "json", stream=out)
    t0 = time.monotonic()
    for i in range(500):
        get_logger("t").info("tick", i=i)
    assert time.monotonic() - t0 < 1.0  # 500 lines against a writer that takes none
    out.taking.set()
    assert flush_logs()  # what was queued is written; the drops are told with the next line
    get_logger("t").info("after")
    assert flush_logs()
    lines = [json.loads(line) for line in out.getvalue().splitlines()]
    assert len(lines) < 500 and lines[-2]["event"].startswith("log_lines_dropped") and lines[-1]["event"] == "after"
    notes = [line for line in lines if "log_lines_dropped" in line["event"]]
    assert notes and all(n["level"] == "warning" for n in notes)
    kept = sum(line["event"] == "tick" for line in lines)
    assert kept + sum(int(n["event"].split()[1]) for n in notes) == 500  # every line written or counted


def test_a_librarys_huge_message_is_cut():
    """pymodbus logs a garbage request from a status-map client in hex: 5 MB lines (before: written whole)."""
    out = io.StringIO()
    setup_logging("info", "json", stream=out)
    logging.getLogger("pymodbus.logging").error("Invalid Modbus protocol id: %s", "0x0 " * 1_000_000)
    get_logger("t").info("ours", data="y" * 5000)  # our own lines are ours to size: kept whole
    assert flush_logs()
    theirs, ours = [json.loads(line) for line in out.getvalue().splitlines()]
    assert len(theirs["event"]) < 2100 and theirs["event"].endswith("(4000028 characters)")
    assert len(ours["data"]) == 5000


def test_a_cell_error_line_keeps_its_traceback_and_its_values_as_they_were():
    """Rendered where it is logged: structlog's exception() has the exception then (in a writer thread there
    is none being handled), and an object changed after the call is logged as it was."""
    out = io.StringIO()
    setup_logging("info", "json", stream=out)
    try:
        1 / 0
    except ZeroDivisionError:
        get_logger("edge.cell").exception("internal_error")
    state = {"a": 1}
    get_logger("t").info("snapshot", state=state)
    logging.getLogger("pymodbus").warning("regs %s", state)
    state["a"] = 2
    assert flush_logs()
    crash, ours, theirs = [json.loads(line) for line in out.getvalue().splitlines()]
    assert "ZeroDivisionError" in crash["exception"] and "Traceback" in crash["exception"]
    assert ours["state"] == {"a": 1} and theirs["event"] == "regs {'a': 1}"


def test_an_exit_with_a_stderr_nobody_reads_is_bounded():
    """The daemon's exit flushes what it can, then goes: logging's own shutdown must not wait on a writer
    stuck in a write (before, it took the stuck handler's lock and the process never exited)."""
    import subprocess
    import sys

    code = ("from edge.logs import setup_logging, get_logger\n"
            "setup_logging('info', 'json')\n"
            "for i in range(3000):\n"
            "    get_logger('t').info('line', i=i, pad='x' * 80)\n")
    child = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        assert child.wait(timeout=15) == 0  # its stderr never read: 300 KB against a 64 KiB pipe
    finally:
        child.kill()
        child.stderr.close()
