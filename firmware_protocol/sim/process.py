"""Start and stop the simulated MCU as a child process (for tests, benches, ``edge simulate``)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
from pathlib import Path


class SimProcess:
    """``with SimProcess(["--time-scale", "20"], exec_log=path) as sim: McuLink(sim.path)``."""

    def __init__(self, args: list[str] | None = None, *, exec_log: str | os.PathLike | None = None,
                 link: str | os.PathLike | None = None, start_timeout_s: float = 10.0):
        self.args = list(args or [])
        if exec_log is not None:
            self.args += ["--exec-log", str(exec_log)]
        if link is not None:
            self.args += ["--link", str(link)]
        self.exec_log = Path(exec_log) if exec_log is not None else None
        self.start_timeout_s = start_timeout_s
        self.proc: subprocess.Popen | None = None
        self.path = ""
        self.stderr = ""
        self._err = None

    def start(self) -> "SimProcess":
        # stderr to a file, not a pipe nobody drains (a full pipe would block the sim)
        self._err = tempfile.TemporaryFile(mode="w+")
        self.proc = subprocess.Popen([sys.executable, "-m", "firmware_protocol.sim", *self.args],
                                     stdout=subprocess.PIPE, stderr=self._err, text=True)
        line = self.proc.stdout.readline().strip()
        if not line:
            raise RuntimeError(f"simulated MCU did not start: {self.stop().strip()}")
        self.path = line
        return self

    def unplug(self) -> str:
        """Yank the cable: the sim reopens on a new pty and prints its path."""
        self.proc.send_signal(signal.SIGUSR1)
        self.path = self.proc.stdout.readline().strip()
        return self.path

    def stop(self) -> str:
        """Terminate; returns the sim's stderr (state changes, noise counts)."""
        if self.proc is None:
            return ""
        if self.proc.poll() is None:
            self.proc.terminate()
        try:
            self.proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self.proc.stdout.close()
        self.proc = None
        self._err.seek(0)
        self.stderr = self._err.read()
        self._err.close()
        return self.stderr

    def __enter__(self) -> "SimProcess":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def read_exec_log(path: str | os.PathLike) -> list[dict]:
    """The executed segments, in execution order."""
    p = Path(path)
    if not p.exists():
        return []
    return [json.loads(line) for line in p.read_text().splitlines() if line.strip()]
