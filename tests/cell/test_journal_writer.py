"""The journal writer against real SQLite: order, a failure kept and retried, a stall, the free-space reserve."""

from __future__ import annotations

import sqlite3
import threading
import time

from edge.cell.journal import Journal
from edge.cell.journal_writer import JournalWriter

from .fakes import FakeVolume
from .helpers import wait_for


def test_writes_land_in_order_and_the_job_future_resolves(tmp_path):
    j = Journal(tmp_path / "j.sqlite")
    w = JournalWriter(j)
    w.begin_cycle(1, "fixture_check")
    w.state(1, "capture")
    fut = w.job(1, {"job_id": 1}, {"ok": True})
    fut.result(5)
    w.state(1, "cut_G1")
    assert w.close()
    j = Journal(tmp_path / "j.sqlite")
    assert [s for _, s in j.events(1)] == ["fixture_check", "capture", "cut_G1"]
    assert j.cycles()[0]["cut_started_at"] is not None


def _cycle_then_locked(path, busy_timeout_s: float):
    """A journal and its writer with cycle 1 begun, and another connection holding the file locked."""
    j = Journal(path, busy_timeout_s=busy_timeout_s)
    w = JournalWriter(j, retry_s=0.05)
    w.begin_cycle(1, "fixture_check").result(5)
    other = sqlite3.connect(path, isolation_level=None)
    other.execute("BEGIN EXCLUSIVE")
    return j, w, other


def test_a_locked_journal_is_an_error_then_every_queued_write_lands(tmp_path):
    j, w, other = _cycle_then_locked(tmp_path / "j.sqlite", 0.05)
    futs = [w.state(1, s) for s in ("capture", "plan", "cut_G1")]
    err = wait_for(lambda: w.error, what="the writer's error")
    assert "locked" in err and not futs[0].done()
    other.execute("COMMIT")
    other.close()
    for f in futs:
        f.result(5)
    assert w.error is None
    assert [s for _, s in j.events(1)] == ["fixture_check", "capture", "plan", "cut_G1"]
    w.close()


def test_a_write_still_waiting_is_behind_for_a_start_before_it_is_an_error(tmp_path):
    """SQLite waits out its busy timeout before a locked journal fails: a start must not begin meanwhile."""
    j, w, other = _cycle_then_locked(tmp_path / "j.sqlite", 2.0)
    fut = w.complete(1)
    lag = wait_for(lambda: w.behind(0.25), what="the write counted as behind")
    assert "waited" in lag and w.error is None and not fut.done()  # not yet an error mid-cycle
    other.execute("COMMIT")
    other.close()
    fut.result(5)
    assert w.behind(0.25) is None
    w.close()


def test_below_the_reserve_writes_are_refused_before_sqlite_is_asked(tmp_path):
    vol = FakeVolume(free_mb=10.0)
    j = Journal(tmp_path / "j.sqlite")
    w = JournalWriter(j, volume=vol, reserve_mb=100.0, retry_s=0.05)
    fut = w.begin_cycle(1, "fixture_check")
    assert "disk full" in wait_for(lambda: w.error, what="the writer's error")
    assert j.cycles() == []
    vol.free = 1e6
    fut.result(5)
    assert w.error is None and len(j.cycles()) == 1
    w.close()


def test_a_write_that_hangs_counts_as_failed():
    release = threading.Event()
    w = JournalWriter(journal=None, stall_s=0.1)
    w.submit(release.wait)
    assert w.error is None
    assert "waited" in wait_for(lambda: w.error, timeout_s=2, what="a stall")
    release.set()
    wait_for(lambda: w.error is None, what="the stall to clear")
    assert w.close()


def test_close_gives_up_on_a_journal_that_stays_broken(tmp_path):
    path = tmp_path / "j.sqlite"
    j = Journal(path, busy_timeout_s=0.01)
    w = JournalWriter(j, retry_s=0.01)
    other = sqlite3.connect(path, isolation_level=None)
    other.execute("BEGIN EXCLUSIVE")
    w.begin_cycle(1, "fixture_check")
    wait_for(lambda: w.error, what="the error")
    t0 = time.monotonic()
    assert w.close(timeout_s=0.5) is False
    assert time.monotonic() - t0 < 3
    other.close()


def test_close_retries_a_write_that_failed_once_instead_of_dropping_the_queue():
    done = []
    failures = [1]

    def flaky(tag):
        if failures[0]:
            failures[0] -= 1
            raise OSError("an I/O hiccup")
        done.append(tag)

    w = JournalWriter(journal=None, retry_s=0.05)
    first, second = w.submit(flaky, "fault row"), w.submit(flaky, "after it")
    wait_for(lambda: w.error, what="the error")
    assert w.close(timeout_s=2.0)                   # before: False at once, both writes dropped
    assert done == ["fault row", "after it"] and first.done() and second.done()


def test_writes_still_unwritten_at_the_deadline_are_failed_not_left_hanging():
    def broken():
        raise OSError("still broken")

    w = JournalWriter(journal=None, retry_s=0.05)
    fut = w.submit(broken)
    wait_for(lambda: w.error, what="the error")
    assert w.close(timeout_s=0.2) is False
    assert fut.done() and fut.exception() is not None
