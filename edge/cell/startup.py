"""Bringing the cell up: install checks first, then the journal, the status map and the devices.

Order, so that nothing is written before the daemon knows it can run:

1. install checks (nothing written): the state directory can be written by
   this user, the segmentation model loads and matches its hash, the camera's
   configuration is accepted. A failure is an ``install``-class error: the
   daemon exits 78 and systemd does not restart it (``INSTALL_CODES``,
   listed in docs/FAULTS.md);
2. the state directory's lock (one daemon per journal), the journal (crash
   recovery; one SQLite cannot use is an install error), the status server,
   the I/O link and the MCU link (retried until ``cell.startup_timeout_s``,
   then exit 1 and systemd retries). The MCU gets STOP the moment its port
   is open;
3. the first state: fault when a cycle was cut into and never finished
   (``unfinished_cycle``), when the MCU was found running a job this journal
   did not send (``mcu_running``), when the MCU is latched (every MCU boots
   latched: ``mcu_fault_reset``), when the journal's last fault was never
   reset (``unreset_fault``: the daemon stopped or died in fault) or the disk
   is low (``disk_low``); else idle.
"""

from __future__ import annotations

import fcntl
import os
import re
import sqlite3
import threading
import time
from pathlib import Path
from typing import Callable

from edge.config import CellConfig
from edge.errors import EdgeError
from edge.files import nearest_existing
from edge.logs import get_logger

from . import devices
from .cell import Cell, Devices
from .faults import BOOT_LATCH
from .interlocks import Interlocks
from .journal import Journal, JournalUnusable, unfinished_message
from .journal_writer import JournalWriter
from .mcu import Mcu
from .notify import Notifier
from .status import StatusPublisher
from .status_server import StatusServer
from .vision import VisionWorker, join_work
from .volume import open_volume

log = get_logger("edge.cell")

EXIT_OK, EXIT_STARTUP, EXIT_INSTALL = 0, 1, 78
# Errors no restart can mend: a person must fix the install or the configuration.
INSTALL_CODES = frozenset({
    "config_invalid", "config_unreadable", "state_dir_unwritable", "state_dir_in_use", "journal_unusable",
    "status_port_unusable",
    "model_missing", "model_hash_mismatch", "model_invalid",
    "camera_config_invalid", "camera_sdk_missing", "handeye_invalid",
})


class InstallError(EdgeError):
    """Exit 78: not restarted."""


def check_state_dir(cfg: CellConfig) -> None:
    """The state directory and the journal's folder exist or can be made, by this user (nothing written)."""
    for wanted in (Path(cfg.cell.state_dir), cfg.journal_path.parent):
        p = nearest_existing(wanted)
        dangling = next((q for q in (wanted, *wanted.parents) if q.is_symlink() and not q.exists()), None)
        if dangling is not None:  # making the folder would fail on it (an unmounted disk, a moved folder)
            raise InstallError("state_dir_unwritable", f"{wanted}: {dangling} is a link to {os.readlink(dangling)}, "
                               "which does not exist (a disk not mounted?) (cell.state_dir, journal.path)")
        if not p.is_dir() or not os.access(p, os.W_OK | os.X_OK):
            raise InstallError("state_dir_unwritable", f"{wanted}: {p} is not a folder this user "
                               f"(uid {os.getuid()}) can write (cell.state_dir, journal.path)")


def check_install(cfg: CellConfig):
    """Step 1: the camera and the mask source, or an InstallError."""
    check_state_dir(cfg)
    refuse_if_in_use(cfg)  # before the camera: the running daemon holds it, and a busy Kinect says less
    masks = install_step(devices.MaskSource, cfg.segmenter)
    # which model (its hash, its strip network, its spine ends' length) the cell plans with, in its log
    log.info("mask_source", **(masks.model or {"source": cfg.segmenter.source}))
    for warning in simulated_inputs(cfg):
        log.warning("simulated_input", message=warning)
    return install_step(devices.open_camera, cfg.camera), masks


def install_step(step: Callable, *args):
    """``step(*args)``, its install-class errors raised as InstallError (exit 78)."""
    try:
        return step(*args)
    except EdgeError as exc:
        if exc.code in INSTALL_CODES:
            raise InstallError(exc.code, exc.message) from exc
        raise


SIMULATED_CAMERAS = frozenset({"synthetic", "sim"})


def simulated_inputs(cfg: CellConfig) -> list[str]:
    """What would make this cell cut from pictures that are not its table's, or plan without the model:
    right for a bench or a simulation, wrong on a line."""
    out = []
    if cfg.camera.kind in SIMULATED_CAMERAS:
        out.append(f"camera.kind = {cfg.camera.kind!r} is a simulated camera: the cell would cut along curves "
                   "planned on generated pictures, not on the table's carcass")
    elif cfg.camera.kind == "replay":
        out.append("camera.kind = 'replay' serves recorded bundles: the cell would cut along curves planned "
                   "on earlier captures, not on the table's carcass")
    if cfg.segmenter.source != "model":
        out.append(f"segmenter.source = {cfg.segmenter.source!r}: masks from the bundles' truth/ folders, "
                   "not from the model (a real camera has none)")
    return out


WORK_JOIN_S = 8.0  # the capture or plan in hand, at exit: well inside the unit's TimeoutStopSec (15 s)
LOCK_RETRY_S = 0.2  # a trial start's probe holds the lock for an instant: the service waits that out


def _lock_folders(cfg: CellConfig) -> list[Path]:
    """The state directory and the journal's folder, once each however they are spelt (a link, a ..)."""
    folders = {}
    for folder in (Path(cfg.cell.state_dir), cfg.journal_path.parent):
        folders.setdefault(folder.resolve(), folder)
    return list(folders.values())


def _in_use(folder: Path) -> InstallError:
    return InstallError("state_dir_in_use", f"{folder} is in use by another edge daemon (its lock is held): "
                        "stop it first (cell.state_dir, journal.path)")


def _cannot_lock(folder: Path, exc: OSError) -> InstallError:
    return InstallError("state_dir_unwritable", f"{folder}: cannot be locked for this daemon "
                        f"({exc.strerror or exc}; cell.state_dir, journal.path)")


class FolderLock:
    """An flock on a folder itself, held until ``close``. A lock file could be deleted under the running
    daemon (by hand, a cleaner, a restore), and a second one would then lock a fresh file and take the
    journal over; the folder holding the journal cannot be."""

    def __init__(self, fd: int):
        self.fd: int | None = fd

    def close(self) -> None:
        if self.fd is not None:
            os.close(self.fd)  # the kernel drops the lock with the last descriptor
            self.fd = None


def _open_folder(folder: Path) -> int:
    return os.open(folder, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)


def _try_lock(fd: int) -> bool:
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return True
    except BlockingIOError:
        return False


def refuse_if_in_use(cfg: CellConfig) -> None:
    """state_dir_in_use at once when another daemon holds the lock; creates nothing, holds nothing."""
    for folder in _lock_folders(cfg):
        try:
            fd = _open_folder(folder)
        except OSError:
            continue  # no folder yet (a first start) or none to open: lock_state decides
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            raise _in_use(folder) from None
        except OSError:
            pass  # a file system without flock: lock_state says so
        finally:
            os.close(fd)  # drops the shared lock at once


def lock_state(cfg: CellConfig) -> list[FolderLock]:
    """One daemon per state directory and journal: an exclusive lock on each folder, held until exit.

    A second daemon (``edge run`` by hand beside the service) would mark the first one's running cut
    interrupted and clear its fault latch. A folder that cannot be made, opened or locked is an install
    error (exit 78), not a start-up one that systemd would retry for ever."""
    held: list[FolderLock] = []
    try:
        for folder in _lock_folders(cfg):
            try:
                folder.mkdir(parents=True, exist_ok=True)
                lock = FolderLock(_open_folder(folder))
            except OSError as exc:
                raise _cannot_lock(folder, exc) from None
            held.append(lock)
            end = time.monotonic() + LOCK_RETRY_S
            try:
                while not _try_lock(lock.fd):
                    if time.monotonic() >= end:
                        raise _in_use(folder)
                    time.sleep(0.01)
            except OSError as exc:
                raise _cannot_lock(folder, exc) from None
    except BaseException:
        for lock in held:
            lock.close()
        raise
    return held


def open_journal(cfg: CellConfig):
    """The journal and what start-up reads from it (recover() first), or an InstallError naming journal.path.

    A journal SQLite cannot open, read or write (corrupt, of a later release, read-only, on a full
    disk) is never replaced by a fresh one: a person must look at it."""
    journal = None
    try:
        journal = Journal(cfg.journal_path, busy_timeout_s=0.5)
        interrupted = journal.recover()
        return journal, interrupted, (journal.counts(), journal.next_cycle_id(), journal.cut_job_ids(),
                                      journal.unreset_fault())
    except (sqlite3.Error, JournalUnusable) as exc:
        if journal is not None:
            journal.close()
        raise journal_unusable(cfg, exc) from exc


def journal_unusable(cfg: CellConfig, exc: Exception) -> InstallError:
    return InstallError("journal_unusable", f"{cfg.journal_path}: {type(exc).__name__}: {exc} (journal.path; "
                        "move the file aside to start a new journal, or free the disk)")


def open_writer(cfg: CellConfig, journal: Journal) -> JournalWriter:
    """The journal's writer thread; its reserve is kept on the journal's own volume (journal.path may
    be on another disk than cell.state_dir)."""
    return JournalWriter(journal, volume=open_volume(cfg.journal_path.parent, cfg.simulate.free_mb_file),
                         reserve_mb=cfg.journal.write_reserve_mb)


def start_status_server(cfg: CellConfig) -> StatusServer:
    st = cfg.modbus.status
    server = StatusServer(st.host, st.port, st.device_id)
    try:
        server.start()
    except OSError as exc:
        raise port_unusable(exc) from exc
    return server


def port_unusable(exc: OSError) -> InstallError:
    return InstallError("status_port_unusable", f"{exc} (modbus.status.host, modbus.status.port: a port "
                        "below 1024 needs privileges the unit does not grant, or another program has it)")


class Started:
    """What start-up opened, closed at exit in reverse order (saw off first)."""

    def __init__(self):
        self.notifier: Notifier | None = None
        self.mcu: Mcu | None = None
        self.interlocks: Interlocks | None = None
        self.camera = None
        self.server: StatusServer | None = None
        self.writer: JournalWriter | None = None
        self.journal: Journal | None = None
        self.locks: list = []

    def shutdown(self) -> None:
        """Saw off, outputs safe, then everything else; never raises. A cycle running now stays
        'running' in the journal, so the next start is in fault as after a crash."""
        if self.notifier:
            self.notifier.stopping()
        for step in (lambda: self.mcu.stop(), lambda: self.interlocks.safe_off(), lambda: self.mcu.close(),
                     lambda: self.interlocks.close(), self._finish_work,
                     lambda: getattr(self.camera, "close", lambda: None)(),
                     lambda: self.server.stop(), lambda: self.writer.close(), lambda: self.journal.close(),
                     lambda: [f.close() for f in self.locks]):
            try:
                step()
            except AttributeError:
                pass  # not opened
            except Exception as exc:  # noqa: BLE001 - at exit
                log.warning("shutdown_step_failed", error=f"{type(exc).__name__}: {exc}")

    def _finish_work(self) -> None:
        """The capture or plan in hand finishes (bounded, within systemd's stop timeout) before the camera
        closes and the interpreter ends: the saw is already off and the outputs safe."""
        if not join_work(WORK_JOIN_S):
            log.warning("shutdown_work_unfinished", timeout_s=WORK_JOIN_S)


def retry_until(deadline: float, fn: Callable[[], None], what: str, stop: threading.Event,
                clock=time.monotonic) -> None:
    while True:
        try:
            fn()
            return
        except EdgeError as exc:
            if clock() >= deadline or stop.is_set():
                raise
            log.warning("device_retry", device=what, code=exc.code, message=exc.message)
            stop.wait(0.5)


def _unreset(fault: dict | None):
    """The fault a restart must not clear (Journal.unreset_fault()), as startup_fault's triple, or None.

    The fault latch lives in the journal: a crash, the watchdog's restart or systemctl never
    stands in for the operator's reset. The MCU's boot latch outside a cycle is left to the MCU,
    which reports it itself while it lasts."""
    if fault is None or (fault["code"] == BOOT_LATCH and fault["cycle_id"] is None):
        return None
    if fault["code"] in ("unreset_fault", "unfinished_cycle"):  # restarted again before a reset: the same words
        return fault["cycle_id"], fault["code"], fault["message"]
    where = f"cycle {fault['cycle_id']}, {fault['state']}" if fault["cycle_id"] is not None else fault["state"]
    return fault["cycle_id"], "unreset_fault", (f"the cell was in fault {fault['code']} ({where}) when the daemon "
                                                "stopped, and no reset followed: check the table, then press reset")


def startup_fault(interrupted, mcu_status, cut_jobs: set[int], low_disk: str | None, unreset: dict | None = None):
    """(cycle_id, code, message) of the fault to start in, or None. ``unreset``: Journal.unreset_fault()."""
    cut = [c for c in interrupted if c.had_cut]
    if cut:
        return cut[-1].cycle_id, "unfinished_cycle", unfinished_message(cut[-1])
    st = mcu_status
    # A job this journal never sent: running, stopped mid-way, or latched by our HELLO mid-job
    # (an MCU latches 'session' when a new host opens a session during a job).
    if st is not None and (st.state == "running" or (st.state != "idle" and st.job_id
                                                     and st.job_id not in cut_jobs)):
        return None, "mcu_running", (f"the MCU was {st.state} with job {st.job_id}, which this journal did "
                                     "not send; it got STOP: check the machine, then press reset")
    unreset_fault = _unreset(unreset)
    if unreset_fault:  # before the MCU's latch: a power loss in fault latches the MCU too, and says less
        return unreset_fault
    if st is not None and st.state == "fault":
        # An MCU boots latched (power-on, reset, watchdog): only the operator's reset unlocks it.
        return None, f"mcu_fault_{st.fault_code}", f"the MCU is latched in fault {st.fault_code}: press reset"
    if low_disk:
        return None, "disk_low", low_disk
    return None


_BUNDLE_CYCLE = re.compile(r"\.?cycle_(\d+)")


def next_cycle_id(journal_next: int, bundle_root: Path) -> int:
    """The journal's next id, or past every cycle the bundles folder already holds: a journal moved aside
    (FAULTS.md, journal_unusable) or one that lost its tail must not reuse the ids of bundles on disk
    (each capture would find its folder taken and fault)."""
    highest = 0
    try:
        with os.scandir(bundle_root) as entries:
            for entry in entries:
                m = _BUNDLE_CYCLE.match(entry.name)
                if m:
                    highest = max(highest, int(m.group(1)))
    except OSError:
        pass  # no bundles folder yet, or unreadable: the journal alone (a capture into it then says why)
    return max(journal_next, highest + 1)


def open_cell(cfg: CellConfig, notifier: Notifier, stop: threading.Event, started: Started) -> Cell:
    started.notifier = notifier
    camera, masks = check_install(cfg)                              # 1: nothing written yet
    started.camera = camera
    started.locks = lock_state(cfg)                                 # 2
    journal, interrupted, (counts, next_id, cut_jobs, unreset) = open_journal(cfg)
    started.journal = journal
    for c in interrupted:
        log.warning("cycle_interrupted", cycle=c.cycle_id, had_cut=c.had_cut, last_state=c.last_state)
    volume = open_volume(cfg.cell.state_dir, cfg.simulate.free_mb_file)
    writer = started.writer = open_writer(cfg, journal)
    server = started.server = start_status_server(cfg) if cfg.modbus.status.enabled else None
    interlocks = started.interlocks = Interlocks(cfg.modbus)
    mcu = started.mcu = Mcu(cfg.mcu)
    deadline = time.monotonic() + cfg.cell.startup_timeout_s
    retry_until(deadline, interlocks.connect, "interlocks", stop)
    retry_until(deadline, mcu.open, "mcu", stop)                  # STOP sent as it opens
    cfg.bundle_root.mkdir(parents=True, exist_ok=True)
    dev = Devices(interlocks, mcu, VisionWorker(cfg, camera, masks, log), writer, volume,
                  StatusPublisher(server, notifier))
    free = volume.free_mb()
    low = (f"{free:.0f} MB free in {cfg.cell.state_dir}, below journal.min_free_mb {cfg.journal.min_free_mb:g}"
           if free < cfg.journal.min_free_mb else None)
    first = startup_fault(interrupted, mcu.status_at_open, cut_jobs, low, unreset)
    cell = Cell(cfg, dev, initial="fault" if first else "idle", next_cycle_id=next_cycle_id(next_id, cfg.bundle_root),
                counts=counts)
    if first:  # a cut cycle found here is startup_fault's first answer, and recover() journalled its fault
        cell.fault_at_start(*first, journalled=any(c.had_cut for c in interrupted))
    cell.prune_later()
    cell.publish(force=True)
    return cell
