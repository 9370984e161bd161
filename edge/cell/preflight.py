"""`edge run --check`: the daemon's install checks, run without starting it.

What start-up's step 1 checks (edge/cell/startup.py), in its order and with
its error codes, a line for each, plus what step 2 would refuse that can be
seen without taking it: the journal read (immutable: nothing written, no
lock), the status port's bind, the free space. Nothing on the line is
reached: the MCU and the I/O device are only opened by the daemon, which
sends STOP the moment the MCU's port is open.

On a running cell (the state directory's lock held) the lock, the journal
and the camera are the daemon's: the configuration and the model are
checked, the rest is said to be not checked.
"""

from __future__ import annotations

import os
import socket
import sqlite3

from edge.config import CellConfig
from edge.files import nearest_existing
from edge.logs import get_logger

from . import devices
from .journal import JournalUnusable, check_readable
from .startup import (InstallError, check_state_dir, install_step, journal_unusable, port_unusable,
                      refuse_if_in_use, simulated_inputs)
from .volume import open_volume

log = get_logger("edge.cell")



def preflight(cfg: CellConfig) -> list[str]:
    """The lines to print, warnings among them, the verdict last; an InstallError (or another EdgeError) as
    start-up raises it."""
    check_state_dir(cfg)
    try:
        refuse_if_in_use(cfg)
        running = False
    except InstallError as exc:
        if exc.code != "state_dir_in_use":
            raise
        running = True
    lines = []
    if running:
        lines.append(f"a daemon is running on {cfg.cell.state_dir}: its lock, journal, camera and status port "
                     "are not checked; the configuration and the model are")
    else:
        _check_journal(cfg)
        lines.append(f"state directory {cfg.cell.state_dir} and journal {cfg.journal_path}: can be made or "
                     "opened, and written by this user")
    masks = install_step(devices.MaskSource, cfg.segmenter)
    lines += _model_lines(masks.model, cfg)
    if not running:
        camera = install_step(devices.open_camera, cfg.camera)
        try:
            camera.close()
        except Exception as exc:  # noqa: BLE001 - a camera that opened but will not close still opened
            log.warning("camera_close_failed", error=str(exc))
        lines.append(f"camera: {cfg.camera.kind}, opened and closed")
        lines += _status_port(cfg)
        lines += _free_space(cfg)
    lines += [f"warning: {w}" for w in simulated_inputs(cfg)]
    port = cfg.mcu.port
    if port.startswith("/") and not os.path.exists(port):  # a URL (socket://, a pty) is not a file to look for
        lines.append(f"warning: mcu.port {port} does not exist now (the daemon retries it for "
                     "cell.startup_timeout_s, then exits 1 and systemd starts it again)")
    lines.append(f"not reached: the MCU ({port}) and the I/O device ({cfg.modbus.host}:{cfg.modbus.port}); "
                 "the daemon's start-up reaches them")
    lines.append("the configuration and the model are fit to start with; the rest is the running daemon's"
                 if running else "fit to start")
    return lines


def _check_journal(cfg: CellConfig) -> None:
    try:
        check_readable(cfg.journal_path)
    except (sqlite3.Error, JournalUnusable) as exc:
        raise journal_unusable(cfg, exc) from exc


def _model_lines(model: dict | None, cfg: CellConfig) -> list[str]:
    if not model:
        return [f"masks: {cfg.segmenter.source} (no model)"]
    lines = [f"model: {model['file']} (sha256 {model['sha256']})"]
    if "spine_model" in model:
        lines.append(f"strip network: {model['spine_model']['file']} (sha256 {model['spine_model']['sha256']})")
    if "spine_end_mm" in model:
        lines.append(f"the model carries the spine's ends on by {model['spine_end_mm']:g} mm")
    return lines


def _status_port(cfg: CellConfig) -> list[str]:
    st = cfg.modbus.status
    if not st.enabled:
        return []
    try:
        socket.create_server((st.host, st.port)).close()  # what the status server will bind, freed at once
    except OSError as exc:
        raise port_unusable(exc) from exc
    return [f"status server: {st.host}:{st.port} can be listened on"]


def _free_space(cfg: CellConfig) -> list[str]:
    try:  # no state directory yet: a first start makes it on the volume of its nearest existing parent
        free = open_volume(nearest_existing(cfg.cell.state_dir), cfg.simulate.free_mb_file).free_mb()
    except OSError as exc:
        return [f"warning: the free space in {cfg.cell.state_dir} cannot be read ({exc})"]
    if free < cfg.journal.min_free_mb:
        return [f"warning: {free:.0f} MB free in {cfg.cell.state_dir}, below journal.min_free_mb "
                f"{cfg.journal.min_free_mb:g}: the daemon would start in fault (disk_low)"]
    return [f"free space: {free:.0f} MB in {cfg.cell.state_dir}"]
