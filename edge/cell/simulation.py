"""The simulated cell end to end: plant I/O server, simulated MCU, camera, and the REAL daemon process.

``Simulation(cfg, out_dir, faults).run(cycles)`` starts the plant's Modbus TCP
server on loopback, the simulated MCU on a pty, and ``edge run`` as its own
process configured for them (camera ``sim`` serving recorded bundles); a
simulated operator then loads, clamps and starts N cycles, watching the
cell through its read-only status map (as the line would), and injects the
faults asked for. Each fault is healed the way an operator would (e-stop
released, guard closed, I/O back) and followed by a reset.

The daemon is restarted whenever it exits without being told to (as
systemd would); each such exit counts in the summary's ``daemon_crashes``.
The summary's ``tick_ms`` merges the ``loop_stats`` every daemon logged.

Fault spec (``--faults``, comma separated; each fires once, and each kind is given once, but for the
cycle numbers of ``camera-fail`` and ``implausible``):

=====================  ========================================================
``estop@STATE``        e-stop pressed when the cell enters STATE
``guard@STATE``        guard opened when the cell enters STATE
``modbus-restart@STATE`` the I/O server killed at STATE, back after 1 s
``kill@STATE``         ``kill -9`` of the daemon at STATE, then restarted (at
                       fault: once the fault is in the journal)
``sigterm@STATE``      SIGTERM to the daemon at STATE (a stop), then restarted
``journal-fail@STATE`` the journal locked by another writer at STATE until the
                       cell faults for it, at least 2 s (its writes fail:
                       SQLite "database is locked")
``disk-full@STATE``    the state volume reads 0 MB free at STATE, until the
                       operator frees space (before pressing reset)
``rod-stuck@STATE``    the push rod jams at STATE (freed by the operator)
``mcu-reset@Gk``       the MCU reboots in the middle of curve Gk
``mcu-idle@Gk``        the MCU drops its job and reports idle mid-Gk
``mcu-silent@Gk``      the MCU's transmitter goes quiet mid-Gk for 3 s (it
                       still hears the host and keeps moving)
``camera-fail@N``      the capture of cycle N fails (cycles numbered by the
                       journal, so across daemon restarts too)
``implausible@N``      cycle N's capture shows a carcass without ribs
``serial-corrupt=P``   each serial byte corrupted with probability P
``serial-drop=P``      each serial frame dropped with probability P
``start-in-fault``     in every fault, start is pressed before reset
=====================  ========================================================

STATE is idle, fixture_check, capture, plan, G1..G5 or push_out; for kill and
sigterm also fault (the daemon stopped while the cell waits for its reset).
A fault no cycle got to (its state, curve or cycle number) is named in the
summary's ``faults_not_injected``, and `edge simulate` exits 1: a run that
tested nothing of what it was asked is no pass.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import signal
import statistics
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pymodbus.client import ModbusTcpClient

from edge.bundle import SPEC_SAMPLES_DIR
from edge.config import CellConfig, render_example, with_overrides
from edge.errors import EdgeError

from .journal import Journal
from .machine import CURVES, STATES
from .plant_sim import PlantIo
from .status_server import CELL_AWAITING_RESET, CELL_STARTING

STATE_BY_CODE = {s.code: s.name for s in STATES} | {CELL_AWAITING_RESET: "awaiting_reset",
                                                    CELL_STARTING: "starting"}
AT_STATE = ("estop", "guard", "modbus-restart", "kill", "sigterm", "journal-fail", "disk-full", "rod-stuck")
AT_CURVE = ("mcu-reset", "mcu-idle", "mcu-silent")
PLAIN_STATES = ("idle", "fixture_check", "capture", "plan", "push_out", *CURVES)
MODBUS_DOWN_S = 1.0
JOURNAL_LOCKED_S = 2.0
JOURNAL_LOCKED_MAX_S = 30.0
MCU_SILENT_S = 3.0
FREE_MB_PLENTY = 1e6


class SpecError(EdgeError):
    pass


@dataclass
class FaultSpec:
    at_state: dict[str, str] = field(default_factory=dict)  # fault -> cell state name (cut_G3, push_out, ...)
    at_curve: dict[str, str] = field(default_factory=dict)  # mcu fault -> curve
    camera_fail: list[int] = field(default_factory=list)
    implausible: list[int] = field(default_factory=list)
    serial_corrupt: float = 0.0
    serial_drop: float = 0.0
    start_in_fault: bool = False

    @classmethod
    def parse(cls, text: str | None) -> "FaultSpec":
        spec = cls()
        seen: set[str] = set()
        for item in filter(None, (t.strip() for t in (text or "").split(","))):
            name, _, arg = item.partition("@")
            kind = item.partition("=")[0] if "=" in item else name
            if kind in seen and kind not in ("camera-fail", "implausible"):  # those take a cycle each
                raise SpecError("fault_spec_invalid", f"{item!r}: {kind} is given twice; each fault fires once")
            seen.add(kind)
            if "=" in item:
                name, _, value = item.partition("=")
                try:
                    p = float(value)
                except ValueError:
                    p = -1.0
                if name not in ("serial-corrupt", "serial-drop") or not 0.0 <= p <= 1.0:
                    raise SpecError("fault_spec_invalid", f"{item!r}: expected serial-corrupt=P or serial-drop=P, 0<=P<=1")
                setattr(spec, name.replace("-", "_"), p)
            elif name in AT_STATE:
                states = PLAIN_STATES + (("fault",) if name in ("kill", "sigterm") else ())
                if arg not in states:
                    raise SpecError("fault_spec_invalid", f"{item!r}: state must be one of {', '.join(states)}")
                if (name, arg) == ("guard", "idle"):  # STATES.md: idle watches the e-stop only; nothing would fault
                    raise SpecError("fault_spec_invalid", f"{item!r}: the guard is no interlock of idle (the start is "
                                    "refused, no fault follows); open it at fixture_check or later")
                spec.at_state[name] = f"cut_{arg}" if arg in CURVES else arg
            elif name in AT_CURVE:
                if arg not in CURVES:
                    raise SpecError("fault_spec_invalid", f"{item!r}: {name}@G1..G5")
                spec.at_curve[name] = arg
            elif name in ("camera-fail", "implausible"):
                if not arg.isdigit() or int(arg) < 1:
                    raise SpecError("fault_spec_invalid", f"{item!r}: expected {name}@N, N >= 1 (cycle N, "
                                    "as the journal numbers them)")
                (spec.camera_fail if name == "camera-fail" else spec.implausible).append(int(arg))
            elif item == "start-in-fault":
                spec.start_in_fault = True
            else:
                raise SpecError("fault_spec_invalid", f"{item!r}: unknown fault (see edge simulate --help)")
        return spec


@dataclass
class Observation:
    """What the operator saw and did (wall-clock times, time.time())."""
    states: list[tuple[float, str]] = field(default_factory=list)
    injected: list[tuple[float, str, str]] = field(default_factory=list)  # (t, fault, state)
    resets: list[float] = field(default_factory=list)
    starts_in_fault: list[float] = field(default_factory=list)
    kills: list[float] = field(default_factory=list)
    crashes: list[tuple[float, int]] = field(default_factory=list)  # (t, exit status) of unasked exits
    stuck: str | None = None


def free_port() -> int:
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def default_sources() -> list[str]:
    """The spec samples the repository ships."""
    return [str(p) for p in sorted(SPEC_SAMPLES_DIR.glob("sample_*")) if (p / "color.png").exists()]


class Simulation:
    def __init__(self, base: CellConfig, out_dir: str | Path, faults: FaultSpec | None = None, *,
                 sources: list[str] | None = None, seed: int = 0, segmenter: str = "truth",
                 daemon_env: dict[str, str] | None = None, daemon_argv: list[str] | None = None):
        self.out = Path(out_dir).resolve()
        self.out.mkdir(parents=True, exist_ok=True)
        self.faults = faults or FaultSpec()
        self.daemon_env = daemon_env or {}
        self.daemon_argv = daemon_argv or [sys.executable, "-m", "edge"]  # tests may wrap the daemon
        self.seed = seed
        self.sources = sources or default_sources()
        if not self.sources:
            raise SpecError("no_sources", "no bundles to serve: pass --sources (docs/samples/ holds none)")
        sim = base.simulate
        self.exec_log = self.out / "mcu_exec.jsonl"
        self.free_mb_file = self.out / "free_mb"
        self.free_mb_file.write_text(f"{FREE_MB_PLENTY}\n")
        self.daemon_log = self.out / "daemon.log"
        io_port, status_port = free_port(), free_port()
        modbus = dataclasses.replace(base.modbus, host="127.0.0.1", port=io_port, timeout_s=0.2,
                                     status=dataclasses.replace(base.modbus.status, host="127.0.0.1", port=status_port))
        self.cfg = with_overrides(dataclasses.replace(base, modbus=modbus),
                                  cell={"state_dir": str(self.out / "state")},
                                  journal={"path": ""},
                                  camera={"kind": "sim", "options": {"sources": self.sources,
                                                                     "fail_at": self.faults.camera_fail,
                                                                     "implausible_at": self.faults.implausible}},
                                  segmenter={"source": segmenter},
                                  simulate={"free_mb_file": str(self.free_mb_file)},
                                  logging={"format": "json"})
        self.config_path = self.out / "cell.toml"
        self.config_path.write_text(render_example(self.cfg))
        self.plant = PlantIo(self.cfg.modbus, time_scale=sim.time_scale, push_rod_travel_s=sim.push_rod_travel_s,
                             clamp_s=sim.clamp_s)
        self.obs = Observation()
        self.daemon: subprocess.Popen | None = None
        self.mcu = None
        self._status: ModbusTcpClient | None = None
        self._completed = 0

    # ------------------------------------------------------------ processes

    def _mcu_args(self) -> list[str]:
        sim = self.cfg.simulate
        args = ["--time-scale", str(sim.time_scale), "--baud", str(sim.mcu_baud), "--seed", str(self.seed)]
        if self.faults.serial_corrupt:
            args += ["--corrupt", str(self.faults.serial_corrupt)]
        if self.faults.serial_drop:
            args += ["--drop", str(self.faults.serial_drop)]
        for fault, flag in (("mcu-reset", "--reset-at-segment"), ("mcu-idle", "--idle-at-segment"),
                            ("mcu-silent", "--mute-at-segment")):
            if fault in self.faults.at_curve:  # the middle of that curve in the first job that runs it
                args += [flag, self.faults.at_curve[fault]]
        if "mcu-silent" in self.faults.at_curve:
            args += ["--mute-s", str(MCU_SILENT_S)]
        return args

    def _start_daemon(self) -> None:
        log = open(self.daemon_log, "ab")
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        env.pop("NOTIFY_SOCKET", None)
        env.update(self.daemon_env)
        self.daemon = subprocess.Popen([*self.daemon_argv, "run", "--config", str(self.config_path)],
                                       stdout=log, stderr=log, env=env)
        log.close()

    def start(self) -> None:
        from firmware_protocol.sim import SimProcess
        logging.getLogger("pymodbus").setLevel(logging.CRITICAL)  # a daemon that is down is expected here
        self.plant.start()
        self.mcu = SimProcess(self._mcu_args(), exec_log=self.exec_log).start()
        self.cfg = with_overrides(self.cfg, mcu={"port": self.mcu.path})
        self.config_path.write_text(render_example(self.cfg))
        self._start_daemon()
        self._status = ModbusTcpClient("127.0.0.1", port=self.cfg.modbus.status.port, timeout=0.5, retries=0)
        self._wait(lambda s: s not in (None, "starting"), 60, "the daemon to come up")

    def stop(self) -> None:
        if self.daemon and self.daemon.poll() is None:
            self.daemon.send_signal(signal.SIGTERM)
            try:
                rc = self.daemon.wait(20)
            except subprocess.TimeoutExpired:
                self.daemon.kill()
                rc = self.daemon.wait()
            if rc != 0:  # the final shutdown must be clean too
                self.obs.crashes.append((time.time(), rc))
        if self._status:
            self._status.close()
        if self.mcu:
            self.mcu.stop()
        self.plant.stop()

    # ------------------------------------------------------------ watching the cell

    def state(self) -> str | None:
        """The cell's state as the line reads it (status map registers 1 and 2); None when unreachable."""
        try:
            r = self._status.read_input_registers(0, count=8, device_id=self.cfg.modbus.status.device_id)
        except Exception:  # noqa: BLE001 - daemon down or restarting
            return None
        if r.isError():
            return None
        name = STATE_BY_CODE.get(r.registers[1])
        if name == "cut" and 1 <= r.registers[2] <= 5:
            name = f"cut_{CURVES[r.registers[2] - 1]}"
        self._completed = (r.registers[3] << 16) | r.registers[4]
        return name

    def _wait(self, pred, timeout_s: float, what: str, on_state=None) -> str | None:
        end = time.monotonic() + timeout_s
        last = None
        while time.monotonic() < end:
            s = self.state()
            if s != last and s is not None:
                self.obs.states.append((time.time(), s))
                last = s
                if on_state:
                    on_state(s)
            if pred(s):
                return s
            if self.daemon and self.daemon.poll() is not None:  # as systemd would: count it, start it again
                self.obs.crashes.append((time.time(), self.daemon.returncode))
                if len(self.obs.crashes) > 3:
                    raise RuntimeError(f"the daemon keeps exiting ({self.daemon.returncode}); see {self.daemon_log}")
                self._start_daemon()
            time.sleep(0.01)
        self.obs.stuck = f"timed out waiting for {what} (state {last})"
        raise TimeoutError(self.obs.stuck)

    # ------------------------------------------------------------ the operator

    def _inject(self, state: str) -> None:
        for fault, at in list(self.faults.at_state.items()):
            if at != state:
                continue
            del self.faults.at_state[fault]
            self.obs.injected.append((time.time(), fault, state))
            if fault == "estop":
                self.plant.set(estop_ok=False)
            elif fault == "guard":
                self.plant.set(guard_closed=False)
            elif fault == "modbus-restart":
                self.plant.kill_server()
                threading.Timer(MODBUS_DOWN_S, self.plant.restart_server).start()
            elif fault == "rod-stuck":
                self.plant.set(rod_stuck=True)
            elif fault in ("kill", "sigterm"):
                if state == "fault":
                    self._wait_journal_closed()  # "while the cell sits in fault": its fault is on disk
                self.obs.kills.append(time.time())
                self.daemon.send_signal(signal.SIGKILL if fault == "kill" else signal.SIGTERM)
                rc = self.daemon.wait()
                if fault == "sigterm" and rc != 0:
                    self.obs.crashes.append((time.time(), rc))
                time.sleep(0.2)
                self._start_daemon()
            elif fault == "journal-fail":
                threading.Thread(target=self._lock_journal, daemon=True).start()
            elif fault == "disk-full":
                self.free_mb_file.write_text("0\n")

    def _wait_journal_closed(self, timeout_s: float = 5.0) -> None:
        """Until the journal holds no cycle still running (the writer thread commits a fault after the state)."""
        import sqlite3
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            db = sqlite3.connect(self.cfg.journal_path, timeout=1.0)
            try:
                if db.execute("SELECT COUNT(*) FROM cycles WHERE outcome = 'running'").fetchone()[0] == 0:
                    return
            finally:
                db.close()
            time.sleep(0.02)

    def _lock_journal(self) -> None:
        """Another writer holds the journal's write lock: the daemon's writes fail until it lets go, which is
        once the cell has faulted for it (at least JOURNAL_LOCKED_S, at most JOURNAL_LOCKED_MAX_S: a fixed
        time could fall between the daemon's writes and fail none)."""
        import sqlite3
        db = sqlite3.connect(self.cfg.journal_path, isolation_level=None, timeout=5.0)
        try:
            db.execute("BEGIN EXCLUSIVE")
            t0 = time.monotonic()
            while time.monotonic() - t0 < JOURNAL_LOCKED_MAX_S:
                seen = self.obs.states[-1][1] if self.obs.states else None  # as the main thread last read it
                if time.monotonic() - t0 >= JOURNAL_LOCKED_S and seen == "fault":
                    break
                time.sleep(0.05)
            db.execute("COMMIT")
        finally:
            db.close()

    def _recover(self) -> None:
        """What an operator does at a faulted cell: make it safe, (optionally press start), press reset."""
        delay = self.cfg.simulate.operator_delay_s / self.cfg.simulate.time_scale
        if self.faults.start_in_fault:
            self.plant.press("start")
            self.obs.starts_in_fault.append(time.time())
            time.sleep(max(0.5, delay))
            self._wait(lambda s: s is not None, 1.0, "state")
        self.plant.set(estop_ok=True, guard_closed=True, rod_stuck=False)
        self.free_mb_file.write_text(f"{FREE_MB_PLENTY}\n")  # the operator frees space
        time.sleep(max(MODBUS_DOWN_S + 0.3, delay) if self.obs.injected and
                   self.obs.injected[-1][1] == "modbus-restart" else delay)
        end = time.monotonic() + 15
        stuck_before = self.obs.stuck
        while time.monotonic() < end:
            self.plant.press("reset")
            self.obs.resets.append(time.time())
            try:
                self._wait(lambda s: s == "idle", 1.5, "idle after reset")
                self.obs.stuck = stuck_before  # an operator presses again; a slow first try is not stuck
                return
            except TimeoutError:
                continue
        raise TimeoutError("the cell did not accept the reset")

    def run(self, cycles: int) -> Observation:
        sim = self.cfg.simulate
        delay = sim.operator_delay_s / sim.time_scale
        try:
            self.start()  # inside: a daemon that never comes up still has its MCU and plant stopped
            s = self._wait(lambda s: s in ("idle", "fault", "awaiting_reset"), 30, "idle or fault", self._inject)
            if s != "idle":  # the MCU's boot latch, or e.g. an unfinished cycle from an earlier run
                self._recover()
            for _ in range(cycles):
                self.plant.clamp(False)
                time.sleep(delay)
                self.plant.set(guard_closed=True)
                self.plant.clamp(True)
                time.sleep(sim.clamp_s / sim.time_scale + delay)
                done_before, kills_before = self._completed, len(self.obs.kills)
                self.plant.press("start")
                self._wait(lambda s: s not in ("idle", None), 5, "the cycle to start", self._inject)
                # ended: faulted, completed, or the daemon stopped before any cut and came back idle
                s = self._wait(lambda s: s == "fault" or (s == "idle" and (self._completed > done_before or
                                                                           len(self.obs.kills) > kills_before)),
                               sim.cycle_timeout_s, "the cycle to end", self._inject)
                if s == "fault":
                    self._recover()
            self.plant.clamp(False)
        except (TimeoutError, RuntimeError) as exc:
            self.obs.stuck = str(exc)
        finally:
            self.stop()
        return self.obs


# ---------------------------------------------------------------- the summary


def not_injected(faults: FaultSpec, rows: list[dict], states_seen: set[str]) -> list[str]:
    """The --faults items that never fired: a state no cycle reached (what fired was taken off
    ``faults.at_state``), a curve no cycle cut, a cycle number the run never got to."""
    out = [f"{fault}@{state.removeprefix('cut_')}" for fault, state in faults.at_state.items()]
    out += [f"{fault}@{curve}" for fault, curve in faults.at_curve.items() if f"cut_{curve}" not in states_seen]
    ids = {r["id"] for r in rows}
    out += [f"{name}@{n}" for name, ns in (("camera-fail", faults.camera_fail), ("implausible", faults.implausible))
            for n in ns if n not in ids]
    return out


def summarize(sim: Simulation, cycles: int) -> dict[str, Any]:
    j = Journal(sim.cfg.journal_path)
    try:
        rows = j.cycles()
        per_state: dict[str, list[float]] = {}
        for r in rows:
            if r["outcome"] != "completed":
                continue
            ev = j.events(r["id"])
            ends = [t for t, _ in ev[1:]] + [r["ended_at"]]
            for (t, s), t_end in zip(ev, ends):
                per_state.setdefault(s, []).append((t_end - t) * 1000)
        import json

        from firmware_protocol.sim import read_exec_log
        ran = read_exec_log(sim.exec_log)
        ran_once = {(e["job_id"], e["curve"], e["segment"]) for e in ran}
        # counted over the jobs the journal still holds (journal.keep_cycles); executed counts each segment
        # once, so a segment run twice cannot stand in for one never run (that is what missing counts)
        sent = executed = missing = 0
        for r in rows:
            # a job reached the MCU only in a cycle that began cutting: the write-ahead commit of one that
            # faulted in plan still lands in the journal, but it was never sent
            if not r["job_json"] or not any(st.startswith("cut_") for _, st in j.events(r["id"])):
                continue
            job = json.loads(r["job_json"])
            segments = [(job["job_id"], c["curve"], i) for c in job["curves"] for i in range(len(c["segments"]))]
            sent += len(segments)
            done = sum(k in ran_once for k in segments)
            executed += done
            if r["outcome"] == "completed":
                missing += len(segments) - done
        # exactly once, and only what the cell sent: over everything the MCU ran, held or not
        duplicated = len(ran) - len(ran_once)
        journalled = j.cut_job_ids()
        unjournalled = sum(e["job_id"] not in journalled for e in ran)
        completed = sum(r["outcome"] == "completed" for r in rows)
        faulted = sum(r["outcome"] in ("faulted", "interrupted") for r in rows)
        return {
            "cycles_requested": cycles,
            "time_scale": sim.cfg.simulate.time_scale,  # state_ms is wall clock; the MCU and plant ran this much faster
            "cycles_completed": completed,
            "cycles_faulted": faulted,
            "faults": [{"cycle": f["cycle_id"], "code": f["code"]} for f in j.faults()],
            "state_ms": {s: round(statistics.median(v), 1) for s, v in per_state.items()},
            "segments_sent": sent,
            "segments_executed": executed,
            "segments_duplicated": duplicated,
            "segments_missing_in_completed_cycles": missing,
            "segments_of_unjournalled_jobs": unjournalled,
            **tick_ms(sim.daemon_log),
            "daemon_crashes": len(sim.obs.crashes),
            "faults_not_injected": not_injected(sim.faults, rows, {st for r in rows for _, st in j.events(r["id"])}),
        }
    finally:
        j.close()


def tick_ms(daemon_log: Path) -> dict[str, dict[str, float]]:
    """Every daemon's last ``loop_stats`` (they are cumulative), merged: p50, p99, max over all ticks,
    wall clock (``tick_ms``) and the main thread's CPU time (``tick_cpu_ms``)."""
    import json

    from .loop import Histogram
    last: dict[int, dict] = {}
    if daemon_log.exists():
        for line in daemon_log.read_text(errors="replace").splitlines():
            if '"loop_stats"' not in line:
                continue
            try:
                rec = json.loads(line)
            except ValueError:
                continue
            last[rec.get("pid", 0)] = rec
    out = {}
    for key, name in (("wall", "tick_ms"), ("cpu", "tick_cpu_ms")):
        h = Histogram()
        for rec in last.values():
            h.merge(rec[key]["bins"], rec[key]["max_ms"])
        out[name] = h.summary()
    return out


def vision_ms(sim: Simulation) -> list[float]:
    """Capture start to job sent, per completed cycle (from the plan results in the journal)."""
    import json
    j = Journal(sim.cfg.journal_path)
    try:
        out = []
        for r in j.cycles():
            if r["timing_json"]:
                t = json.loads(r["timing_json"])
                if "vision_total" in t:
                    out.append(t["vision_total"])
        return out
    finally:
        j.close()
