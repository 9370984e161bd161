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


def test_key_value_on_a_terminal():
    out = Tty()
    setup_logging("debug", "auto", stream=out)
    get_logger("t").info("state", state="cut_G2")
    line = out.getvalue().strip()
    assert "event='state'" in line and "state='cut_G2'" in line and not line.startswith("{")
