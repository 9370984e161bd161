"""Logs: JSON lines when not a terminal (journald), key=value on a terminal, stdlib loggers included."""

from __future__ import annotations

import io
import json
import logging

from edge.logs import get_logger, setup_logging


class Tty(io.StringIO):
    def isatty(self):
        return True


def test_json_lines_when_not_a_tty():
    out = io.StringIO()
    setup_logging("info", "auto", stream=out)
    get_logger("t").info("fault", code="estop", cycle=3)
    get_logger("t").debug("hidden")
    logging.getLogger("firmware_protocol.link").warning("port %s gone", "/dev/pts/9")
    lines = [json.loads(line) for line in out.getvalue().splitlines()]
    assert lines[0]["event"] == "fault" and lines[0]["code"] == "estop" and lines[0]["level"] == "info"
    assert "timestamp" in lines[0] and len(lines) == 2
    assert lines[1]["event"] == "port /dev/pts/9 gone" and lines[1]["level"] == "warning"


def test_every_line_names_the_cell_when_given():
    """cell.name is what tells the lines of several cells apart where their logs are gathered."""
    out = io.StringIO()
    setup_logging("info", "json", stream=out, cell="line-3")
    get_logger("t").info("state", state="idle")
    logging.getLogger("pymodbus").warning("connection lost")
    lines = [json.loads(line) for line in out.getvalue().splitlines()]
    assert [line["cell"] for line in lines] == ["line-3", "line-3"]


def test_key_value_on_a_terminal():
    out = Tty()
    setup_logging("debug", "auto", stream=out)
    get_logger("t").info("state", state="cut_G2")
    line = out.getvalue().strip()
    assert "event='state'" in line and "state='cut_G2'" in line and not line.startswith("{")


def test_a_librarys_traceback_is_in_its_line():
    """firmware_protocol logs 'STOP failed' with the exception: the traceback must reach journald."""
    out = io.StringIO()
    setup_logging("info", "json", stream=out)
    try:
        raise OSError(5, "Input/output error")
    except OSError:
        logging.getLogger("firmware_protocol.link").exception("STOP failed on %s", "/dev/ttyACM0")
    line = json.loads(out.getvalue().splitlines()[-1])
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
    lines = path.read_text().splitlines()
    assert len(lines) == 1200 and all(json.loads(line) for line in lines)
