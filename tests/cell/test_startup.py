"""Start-up: install-class errors exit 78 with nothing written; STOP on every MCU open; mcu_running.

Real processes: `edge run` as systemd runs it, the simulated MCU on a pty.
"""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time

import pytest

from edge.cell.mcu import Mcu
from edge.cell.startup import (EXIT_INSTALL, InstallError, lock_state, open_journal, open_writer,
                               start_status_server, startup_fault)
from edge.config import CellConfig, render_example, with_overrides
from edge.segment.model_file import sha256_of_file
from firmware_protocol.job import job_from_curves
from firmware_protocol.link import McuLink
from firmware_protocol.sim import SimProcess, read_exec_log

from .helpers import free_port, wait_for


def edge_run(tmp_path, edit=lambda text: text, args=(), **sections):
    cfg = with_overrides(CellConfig(), cell={"state_dir": str(tmp_path / "state"), "startup_timeout_s": 0.5,
                                             **sections.pop("cell", {})},
                         modbus={"host": "127.0.0.1", "port": free_port()}, **sections)
    cfg = with_overrides(cfg, modbus={"status": with_overrides(cfg, modbus={}).modbus.status.__class__(
        enabled=True, host="127.0.0.1", port=free_port())})
    path = tmp_path / "cell.toml"
    path.write_text(edit(render_example(cfg)))
    return subprocess.run([sys.executable, "-m", "edge", "run", "--config", str(path), *args], capture_output=True,
                          text=True, timeout=120)


def test_a_model_that_is_not_the_expected_one_exits_78_before_writing_anything(tmp_path):
    import hashlib

    from edge.segment.infer import default_model_path
    model = default_model_path()
    good = hashlib.sha256(model.read_bytes()).hexdigest()
    r = edge_run(tmp_path, edit=lambda t: t.replace(good, "0" * 64),  # a file that is not the one named
                 segmenter={"source": "model", "model_path": str(model), "expected_sha256": good})
    assert r.returncode == EXIT_INSTALL, r.stderr[-2000:]
    assert "segmenter.expected_sha256" in r.stdout + r.stderr and "changed or truncated" in r.stdout + r.stderr
    assert not (tmp_path / "state").exists()  # no journal, no bundle folder


def test_a_state_dir_that_cannot_be_written_exits_78(tmp_path):
    (tmp_path / "blocker").write_text("a file where the state folder's parent should be")
    r = edge_run(tmp_path, cell={"state_dir": str(tmp_path / "blocker" / "state")}, segmenter={"source": "truth"})
    assert r.returncode == EXIT_INSTALL and "state_dir_unwritable" in r.stdout + r.stderr


def test_camera_options_the_camera_does_not_take_exit_78(tmp_path):
    r = edge_run(tmp_path, segmenter={"source": "truth"}, camera={"kind": "sim", "options": {"sources": ["/nowhere"],
                                                                                           "lens": "fisheye"}})
    assert r.returncode == EXIT_INSTALL and "camera_config_invalid" in r.stdout + r.stderr
    assert not (tmp_path / "state").exists()


def test_io_that_does_not_answer_exits_1_to_be_retried(tmp_path, sample_bundles):
    r = edge_run(tmp_path, segmenter={"source": "truth"},
                 camera={"kind": "sim", "options": {"sources": [str(sample_bundles[0])]}})
    assert r.returncode == 1 and "modbus_lost" in r.stdout + r.stderr


def test_an_mcu_found_running_gets_stop_on_open_and_is_a_fault(tmp_path):
    log = tmp_path / "exec.jsonl"
    curves = {f"G{k}": [(400 + 150 * k + 5 * i, 300 + 3 * i, 30) for i in range(60)] for k in range(1, 6)}
    with SimProcess(["--time-scale", "1", "--watchdog-ms", "1000"], exec_log=log) as sim:
        other = McuLink(sim.path)  # another host (a tool, an old daemon) starts a job, then goes away
        other.open()
        other.clear_fault()
        other.start_job(job_from_curves(41, curves))
        end = time.monotonic() + 10
        while other.poll(0.02).state != "running" or not read_exec_log(log):
            assert time.monotonic() < end
        other.close()  # no STOP: the MCU runs on until its watchdog (1 s)
        mcu = Mcu(with_overrides(CellConfig(), mcu={"port": sim.path}).mcu)
        mcu.open()
        opened_t = time.time()
        try:
            st = mcu.status_at_open
            # STOP goes out before HELLO: stopped (or still braking) mid-job, never idle
            assert st.state in ("running", "stopped") and st.job_id == 41
            assert startup_fault([], st, cut_jobs=set(), low_disk=None)[1] == "mcu_running"
            end = time.monotonic() + 2
            while mcu.status().state == "running":
                mcu.poll(0.0)
                assert time.monotonic() < end, "the MCU did not stop after the open's STOP"
                time.sleep(0.01)
        finally:
            mcu.close()
    late = [r for r in read_exec_log(log) if r["wall_s"] > opened_t + 0.5]  # braking takes what it takes
    assert late == [], f"{len(late)} segments executed after the open's STOP"


def _cfg(tmp_path, **journal):
    return with_overrides(CellConfig(), cell={"state_dir": str(tmp_path / "state")}, journal=journal)


@pytest.mark.parametrize("damage", ["random", "truncated"])
def test_a_journal_sqlite_cannot_read_exits_78_naming_it_and_is_kept(tmp_path, damage):
    from edge.cell.journal import Journal

    cfg = _cfg(tmp_path)
    j = Journal(cfg.journal_path)
    for _ in range(200):
        j.begin_cycle("fixture_check")
    j.close()
    path = cfg.journal_path
    path.write_bytes(os.urandom(8192) if damage == "random" else path.read_bytes()[:3000])
    before = path.read_bytes()
    with pytest.raises(InstallError) as e:
        open_journal(cfg)
    assert e.value.code == "journal_unusable" and str(path) in e.value.message and "journal.path" in e.value.message
    assert path.read_bytes() == before  # never replaced by a fresh journal


def test_one_daemon_per_state_directory(tmp_path):
    cfg = _cfg(tmp_path)
    held = lock_state(cfg)
    with pytest.raises(InstallError) as e:
        lock_state(cfg)
    assert e.value.code == "state_dir_in_use"
    for f in held:
        f.close()  # the first daemon exits (or dies: the kernel drops its lock)
    for f in lock_state(cfg):
        f.close()


def test_a_trial_starts_probe_never_turns_the_service_away(tmp_path):
    """refuse_if_in_use holds the lock for an instant; a service starting in that instant waits it out."""
    from edge.cell.startup import refuse_if_in_use

    cfg = _cfg(tmp_path)
    for f in lock_state(cfg):
        f.close()  # the lock file exists, as after any earlier start
    stop = threading.Event()

    def probe():
        while not stop.is_set():
            try:
                refuse_if_in_use(cfg)
            except InstallError:
                pass  # the service held it just then: the trial start is the one refused, rightly

    t = threading.Thread(target=probe)
    t.start()
    try:
        for _ in range(300):  # before: refused state_dir_in_use about one time in fifteen
            for f in lock_state(cfg):
                f.close()
    finally:
        stop.set()
        t.join()


def test_the_journal_in_the_state_directory_spelt_another_way_is_one_lock(tmp_path):
    (tmp_path / "link").symlink_to(tmp_path / "state", target_is_directory=True)
    (tmp_path / "state").mkdir()
    for journal in (tmp_path / "state" / ".." / "state" / "journal.sqlite", tmp_path / "link" / "journal.sqlite"):
        cfg = with_overrides(_cfg(tmp_path), journal={"path": str(journal)})
        held = lock_state(cfg)  # before: state_dir_in_use, the daemon against itself
        assert len(held) == 1
        held[0].close()


def test_a_lock_path_that_is_a_fifo_does_not_hang_the_start(tmp_path):
    from edge.cell.startup import refuse_if_in_use

    cfg = _cfg(tmp_path)
    (tmp_path / "state").mkdir()
    os.mkfifo(tmp_path / "state" / "edge-cell.lock")
    t = threading.Thread(target=refuse_if_in_use, args=(cfg,), daemon=True)  # daemon: a hang fails, not stalls
    t.start()
    t.join(2.0)
    assert not t.is_alive()  # before: blocked for ever opening it


def test_a_second_daemon_on_a_running_cells_state_dir_exits_78_and_touches_nothing(tmp_path):
    from edge.cell.journal import Journal

    cfg = _cfg(tmp_path)
    j = Journal(cfg.journal_path)  # the running daemon's cycle, mid-cut
    c = j.begin_cycle("fixture_check")
    j.job(c, {"job_id": c})
    j.state(c, "cut_G2")
    held = lock_state(cfg)
    try:
        r = edge_run(tmp_path, segmenter={"source": "truth"}, camera={"kind": "synthetic"})
        assert r.returncode == EXIT_INSTALL and "state_dir_in_use" in r.stdout + r.stderr
        assert "camera_opened" not in r.stdout + r.stderr  # the running daemon's camera is left alone
        assert [x["outcome"] for x in j.cycles()] == ["running"]  # before: marked interrupted under the cut
    finally:
        for f in held:
            f.close()
        j.close()


def test_a_start_that_fails_after_recovery_keeps_the_unfinished_cycle(tmp_path, sample_bundles):
    from edge.cell.journal import Journal

    cfg = _cfg(tmp_path)
    j = Journal(cfg.journal_path)  # a power loss mid-cut
    c = j.begin_cycle("fixture_check")
    j.job(c, {"job_id": c})
    j.state(c, "cut_G3")
    j.close()
    camera = {"kind": "sim", "options": {"sources": [str(sample_bundles[0])]}}
    r = edge_run(tmp_path, segmenter={"source": "truth"}, camera=camera)  # the I/O is not up yet
    assert r.returncode == 1 and "modbus_lost" in r.stdout + r.stderr
    said = [line for line in (r.stdout + r.stderr).splitlines() if "mask_source" in line]
    assert said and "truth" in said[0]  # the log says what the cell plans from, before the devices
    j = Journal(cfg.journal_path)
    interrupted = j.recover()
    unreset = j.unreset_fault()
    j.close()
    assert interrupted == []  # the first start closed the cycle ...
    first = startup_fault(interrupted, None, {c}, None, unreset)
    assert first is not None and first[:2] == (c, "unfinished_cycle")  # ... and its fault still holds the next start


def test_sigterm_while_the_devices_come_up_is_a_clean_stop(tmp_path, sample_bundles):
    cfg = with_overrides(CellConfig(), cell={"state_dir": str(tmp_path / "state"), "startup_timeout_s": 60.0},
                         modbus={"host": "127.0.0.1", "port": free_port()}, segmenter={"source": "truth"},
                         camera={"kind": "sim", "options": {"sources": [str(sample_bundles[0])]}})
    cfg = with_overrides(cfg, modbus={"status": cfg.modbus.status.__class__(host="127.0.0.1", port=free_port())})
    path = tmp_path / "cell.toml"
    path.write_text(render_example(cfg))
    p = subprocess.Popen([sys.executable, "-m", "edge", "run", "--config", str(path)], stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, text=True)
    try:
        for line in p.stdout:  # the I/O does not answer: it retries
            if "device_retry" in line:
                break
        p.send_signal(signal.SIGTERM)
        rest = p.communicate(timeout=20)[0]
    finally:
        p.kill()
    assert p.returncode == 0, rest[-2000:]  # before: 1 and startup_failed, which systemd restarts
    assert "stopped_during_startup" in rest


def test_a_status_port_it_cannot_listen_on_is_named(tmp_path):
    busy = socket.create_server(("127.0.0.1", 0))
    try:
        cfg = with_overrides(CellConfig(), modbus={"status": CellConfig().modbus.status.__class__(
            host="127.0.0.1", port=busy.getsockname()[1])})
        with pytest.raises(InstallError) as e:
            start_status_server(cfg)
        assert e.value.code == "status_port_unusable" and "modbus.status.port" in e.value.message
    finally:
        busy.close()


def test_the_journal_reserve_is_kept_on_the_journals_own_volume(tmp_path, monkeypatch):
    import shutil
    from collections import namedtuple

    from edge.cell.journal import Journal

    journal_dir, state_dir = tmp_path / "journal_disk", tmp_path / "state"
    journal_dir.mkdir()
    cfg = with_overrides(CellConfig(), cell={"state_dir": str(state_dir)},
                         journal={"path": str(journal_dir / "j.sqlite"), "write_reserve_mb": 1.0})
    usage, real = namedtuple("usage", "total used free"), shutil.disk_usage

    def disk_usage(p):  # the journal's disk nearly full, the state directory's roomy
        return usage(10**9, 10**9, 70_000) if str(p).startswith(str(journal_dir)) else real(p)

    monkeypatch.setattr(shutil, "disk_usage", disk_usage)
    writer = open_writer(cfg, Journal(cfg.journal_path))
    try:
        writer.fault(None, "idle", "estop", "e-stop")
        wait_for(lambda: writer.error, 5, what="the write refused")  # before: accepted, the state dir's disk checked
        assert "journal.write_reserve_mb" in writer.error
    finally:
        writer.close(timeout_s=0.5)


def test_a_notify_socket_that_is_not_read_never_blocks_the_loop():
    """A stalled PID 1 fills the datagram queue; the watchdog ping from the main loop must not wait on it."""
    import threading

    from edge.cell.notify import Notifier

    name = f"@edge-test-notify-{os.getpid()}"
    sink = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sink.bind("\0" + name[1:])  # bound, never read
    try:
        n = Notifier({"NOTIFY_SOCKET": name, "WATCHDOG_USEC": "1000000"})
        done = threading.Event()

        def pings():
            for _ in range(2000):  # far past the queue's length (net.unix.max_dgram_qlen)
                n.watchdog()
            done.set()

        threading.Thread(target=pings, daemon=True).start()
        assert done.wait(10), "a notify send blocked"  # before: the 11th sendto waited for ever
    finally:
        sink.close()


def test_the_next_cycle_is_past_every_bundle_on_disk(tmp_path):
    from edge.cell.startup import next_cycle_id

    root = tmp_path / "bundles"
    assert next_cycle_id(4, root) == 4  # no bundles folder yet: the journal's
    root.mkdir()
    (root / "cycle_000007").mkdir()
    (root / ".cycle_000009.x1y2.tmp").mkdir()  # a capture a crash cut short
    (root / "cycle_000011_overlay.png").write_bytes(b"")
    (root / "notes.txt").write_text("x")
    assert next_cycle_id(1, root) == 12
    assert next_cycle_id(20, root) == 20


def test_deleting_files_under_a_running_daemon_never_lets_a_second_one_in(tmp_path):
    """The lock is the folder's own: before, it was a file, and a second daemon started after the file was
    removed (by hand, a tmp cleaner, a restore) locked a fresh one and took the journal over."""
    cfg = _cfg(tmp_path)
    held = lock_state(cfg)
    try:
        for p in (tmp_path / "state").iterdir():
            if p.is_file():
                p.unlink()
        with pytest.raises(InstallError) as e:
            lock_state(cfg)
        assert e.value.code == "state_dir_in_use"
    finally:
        for f in held:
            f.close()


def test_a_state_dir_that_cannot_be_locked_exits_78_naming_it(tmp_path):
    """A path that is a file, or a folder the lock cannot be taken on: an install error (before: exit 1,
    retried by systemd for ever)."""
    (tmp_path / "state").write_text("not a folder")
    with pytest.raises(InstallError) as e:
        lock_state(_cfg(tmp_path))
    assert e.value.code == "state_dir_unwritable" and "state" in e.value.message


def test_check_runs_the_install_checks_and_exits_without_writing_or_reaching_the_line(tmp_path, sample_bundles):
    """`edge run --check`: 0 and what it checked; the I/O device configured here does not answer, and is not
    reached (a start would exit 1, modbus_lost)."""
    from edge.segment.infer import default_model_path
    model = default_model_path()
    r = edge_run(tmp_path, args=["--check"], segmenter={"source": "model"},
                 camera={"kind": "sim", "options": {"sources": [str(sample_bundles[0])]}})
    assert r.returncode == 0, r.stderr[-2000:]
    assert str(model) in r.stdout and sha256_of_file(model) in r.stdout and "fit to start" in r.stdout
    assert "modbus_lost" not in r.stdout + r.stderr and "not reached" in r.stdout
    assert not (tmp_path / "state").exists()


def test_check_refuses_what_the_daemon_would_refuse_with_its_code(tmp_path):
    from edge.segment.infer import default_model_path
    model = default_model_path()
    good = sha256_of_file(model)
    r = edge_run(tmp_path, args=["--check"], edit=lambda t: t.replace(good, "0" * 64),
                 segmenter={"source": "model", "model_path": str(model), "expected_sha256": good})
    assert r.returncode == EXIT_INSTALL and "segmenter.expected_sha256" in r.stderr, r.stderr[-2000:]
    assert "fit to start" not in r.stdout and not (tmp_path / "state").exists()


def test_check_on_a_running_cell_checks_the_configuration_and_the_model_and_says_what_it_left(tmp_path):
    from edge.segment.infer import default_model_path
    model = default_model_path()
    cfg = _cfg(tmp_path)
    held = lock_state(cfg)  # what a running daemon holds
    try:
        fine = edge_run(tmp_path, args=["--check"], cell={"state_dir": cfg.cell.state_dir},
                        segmenter={"source": "model"}, camera={"kind": "synthetic"})
        wrong = edge_run(tmp_path, args=["--check"], cell={"state_dir": cfg.cell.state_dir},
                         edit=lambda t: t.replace(sha256_of_file(model), "0" * 64),
                         segmenter={"source": "model", "model_path": str(model), "expected_sha256": sha256_of_file(model)})
    finally:
        for f in held:
            f.close()
    assert fine.returncode == 0, fine.stderr[-2000:]
    assert "a daemon is running" in fine.stdout and sha256_of_file(model) in fine.stdout
    assert "fit to start with; the rest is the running daemon's" in fine.stdout and "opened and closed" not in fine.stdout
    assert wrong.returncode == EXIT_INSTALL and "segmenter.expected_sha256" in wrong.stderr


def test_a_state_dir_behind_a_link_to_nothing_is_named_by_check_and_by_the_daemon(tmp_path):
    (tmp_path / "data").symlink_to(tmp_path / "unmounted_disk")
    for args in (["--check"], []):
        r = edge_run(tmp_path, args=args, cell={"state_dir": str(tmp_path / "data" / "state")},
                     segmenter={"source": "truth"}, camera={"kind": "synthetic"})
        assert r.returncode == EXIT_INSTALL, (args, r.stderr[-2000:])
        assert "state_dir_unwritable" in r.stdout + r.stderr and "which does not exist" in r.stdout + r.stderr
        assert not (tmp_path / "unmounted_disk").exists()


def test_check_refuses_a_damaged_journal_without_touching_it(tmp_path):
    journal = tmp_path / "state" / "journal.sqlite"
    journal.parent.mkdir()
    journal.write_bytes(b"SQLite format 3\x00" + bytes(range(256)) * 16)
    before = (journal.read_bytes(), journal.stat().st_mtime_ns, sorted(p.name for p in journal.parent.iterdir()))
    r = edge_run(tmp_path, args=["--check"], segmenter={"source": "truth"}, camera={"kind": "synthetic"})
    assert r.returncode == EXIT_INSTALL and "journal_unusable" in r.stderr, r.stderr[-2000:]
    assert (journal.read_bytes(), journal.stat().st_mtime_ns, sorted(p.name for p in journal.parent.iterdir())) == before


def test_check_reads_a_good_journal_without_writing_it(tmp_path):
    cfg = _cfg(tmp_path)
    journal, *_ = open_journal(cfg)
    journal.begin_cycle("capture")
    journal.close()
    folder = cfg.journal_path.parent
    before = {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in folder.iterdir()}
    r = edge_run(tmp_path, args=["--check"], segmenter={"source": "truth"}, camera={"kind": "synthetic"})
    assert r.returncode == 0, r.stderr[-2000:]
    assert {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in folder.iterdir()} == before


def test_check_warns_of_a_simulated_camera_masks_from_truth_and_a_low_disk(tmp_path):
    free = tmp_path / "free_mb"
    free.write_text("0")
    r = edge_run(tmp_path, args=["--check"], segmenter={"source": "truth"}, camera={"kind": "synthetic"},
                 simulate={"free_mb_file": str(free)})
    assert r.returncode == 0, r.stderr[-2000:]
    warnings = [line for line in r.stdout.splitlines() if line.startswith("warning:")]
    assert any("simulated camera" in w for w in warnings) and any("segmenter.source = 'truth'" in w for w in warnings)
    assert any("disk_low" in w for w in warnings)


def test_check_names_a_status_port_another_program_has(tmp_path):
    with socket.create_server(("127.0.0.1", 0)) as taken:
        port = taken.getsockname()[1]
        r = edge_run(tmp_path, args=["--check"], segmenter={"source": "truth"}, camera={"kind": "synthetic"},
                     edit=lambda t: re.sub(r"(\[modbus\.status\][^\[]*?\nport = )\d+", rf"\g<1>{port}", t))
    assert r.returncode == EXIT_INSTALL and "status_port_unusable" in r.stderr, r.stderr[-2000:]
