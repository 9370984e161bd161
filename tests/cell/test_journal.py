"""The cycle journal: durable records, recovery after a crash, nothing lost to kill -9."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap

import pytest

from edge.cell.journal import Journal

from .helpers import wait_for


def test_a_cycle_record(tmp_path):
    j = Journal(tmp_path / "j.sqlite")
    assert j.db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert j.db.execute("PRAGMA synchronous").fetchone()[0] == 2  # FULL
    c = j.begin_cycle("fixture_check")
    for s in ("capture", "plan"):
        j.state(c, s)
    j.bundle(c, "/x/cycle_000001")
    j.plan(c, {"ok": True})
    j.job(c, {"job_id": c, "curves": []})
    j.state(c, "cut_G1")
    j.ack(c, "G1", 10, 9)
    j.complete(c)
    row = j.cycles()[0]
    assert row["outcome"] == "completed" and row["bundle_path"] == "/x/cycle_000001" and row["cut_started_at"]
    assert [s for _, s in j.events(c)] == ["fixture_check", "capture", "plan", "cut_G1"]
    assert j.acks(c)[0][1:] == ("G1", 10, 9)
    assert j.recover() == [] and j.counts() == (1, 0)


def test_recovery_tells_a_cut_from_an_early_stop(tmp_path):
    j = Journal(tmp_path / "j.sqlite")
    early = j.begin_cycle("fixture_check")
    j.state(early, "capture")
    cut = j.begin_cycle("fixture_check")
    j.job(cut, {"job_id": cut})
    j.state(cut, "cut_G2")
    j.close()
    j = Journal(tmp_path / "j.sqlite")
    got = j.recover()
    assert [(i.cycle_id, i.had_cut, i.last_state) for i in got] == [(early, False, "capture"), (cut, True, "cut_G2")]
    assert {r["outcome"] for r in j.cycles()} == {"interrupted"}
    assert all(r["ended_at"] is not None for r in j.cycles())  # ended, at the recovery
    assert j.recover() == []  # handled once
    assert j.counts() == (0, 2)  # a cycle a crash cut short counts as faulted (status register 5)


def test_a_cycle_keeps_its_first_fault_and_a_completed_one_stays_completed(tmp_path):
    """The first fault is the cause; what follows while the cell sits in fault (an e-stop pressed to make it
    safe) must not replace it, nor turn a completed cycle into a faulted one and move the counters."""
    j = Journal(tmp_path / "j.sqlite")
    done = j.begin_cycle("fixture_check")
    j.complete(done)
    j.fault(done, "idle", "push_rod_timeout", "late")
    c = j.begin_cycle("fixture_check")
    j.fault(c, "cut_G2", "guard_open", "the guard opened")
    j.fault(c, "fault", "estop", "pressed to make it safe")
    rows = {r["id"]: r for r in j.cycles()}
    assert (rows[done]["outcome"], rows[done]["fault_code"]) == ("completed", None)
    assert (rows[c]["outcome"], rows[c]["fault_code"]) == ("faulted", "guard_open")
    assert j.counts() == (1, 1)
    assert [f["code"] for f in j.faults()] == ["push_rod_timeout", "guard_open", "estop"]  # every fault logged
    j.close()


def test_nothing_committed_is_lost_to_kill_9(tmp_path):
    path = tmp_path / "j.sqlite"
    script = textwrap.dedent(f"""
        import sys
        from edge.cell.journal import Journal
        j = Journal({str(path)!r})
        n = 0
        while True:
            c = j.begin_cycle("fixture_check")
            j.job(c, {{"job_id": c}})
            j.state(c, "cut_G1")
            n += 1
            print(c, flush=True)
    """)
    p = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    last = 0
    for _ in range(40):
        last = int(p.stdout.readline())
    os.kill(p.pid, signal.SIGKILL)
    p.wait()
    j = Journal(path)
    rows = j.cycles()
    assert len(rows) >= last  # every cycle reported as written is there
    for r in rows[:last]:
        assert r["job_json"] and [s for _, s in j.events(r["id"])] == ["fixture_check", "cut_G1"]
    # Every cycle reported written had begun cutting; the kill may land inside the next one,
    # between its begin and its first cut state.
    assert all(i.had_cut for i in j.recover() if i.cycle_id <= last)
    assert wait_for(lambda: j.db.execute("PRAGMA integrity_check").fetchone()[0] == "ok")


def test_the_fault_latch_outlives_the_process(tmp_path):
    j = Journal(tmp_path / "j.sqlite")
    assert j.unreset_fault() is None  # a fresh journal: nothing to reset
    c = j.begin_cycle("fixture_check")
    j.fault(c, "cut_G2", "guard_open", "guard opened")
    j.close()
    j = Journal(tmp_path / "j.sqlite")  # the daemon died in fault
    f = j.unreset_fault()
    assert (f["cycle_id"], f["state"], f["code"]) == (c, "cut_G2", "guard_open")
    j.fault(None, "fault", "modbus_lost", "gone")  # the newest of several unreset faults
    assert j.unreset_fault()["code"] == "modbus_lost"
    j.reset("modbus_lost")
    assert j.unreset_fault() is None
    j.fault(None, "idle", "estop", "e-stop")  # a fault after the reset is a new latch
    assert j.unreset_fault()["code"] == "estop"
    j.reset("estop")
    j.close()
    assert Journal(tmp_path / "j.sqlite").unreset_fault() is None


def test_recovery_journals_the_unfinished_cycle_in_the_same_commit(tmp_path):
    """The latch must hold whatever stops the start after recover() (the I/O not up yet, a crash)."""
    j = Journal(tmp_path / "j.sqlite")
    early = j.begin_cycle("fixture_check")
    cut = j.begin_cycle("fixture_check")
    j.job(cut, {"job_id": cut})
    j.state(cut, "cut_G3")
    j.close()
    j = Journal(tmp_path / "j.sqlite")
    assert [i.cycle_id for i in j.recover()] == [early, cut]
    j.close()  # the start fails here
    j = Journal(tmp_path / "j.sqlite")
    assert j.recover() == []
    f = j.unreset_fault()
    assert (f["cycle_id"], f["code"], f["state"]) == (cut, "unfinished_cycle", "startup")
    assert "cut_G3" in f["message"]
    assert [r["code"] for r in j.faults()] == ["unfinished_cycle"]  # none for the cycle that never cut


# The schemas of earlier releases, as they created their tables (no user_version).
SCHEMA_1 = """
CREATE TABLE cycles (id INTEGER PRIMARY KEY, started_at REAL NOT NULL, ended_at REAL,
    outcome TEXT NOT NULL DEFAULT 'running', bundle_path TEXT, plan_json TEXT, job_json TEXT,
    cut_started_at REAL, fault_code TEXT, fault_message TEXT);
CREATE TABLE events (cycle_id INTEGER NOT NULL REFERENCES cycles(id), t REAL NOT NULL, state TEXT NOT NULL);
CREATE TABLE acks (cycle_id INTEGER NOT NULL REFERENCES cycles(id), t REAL NOT NULL, curve TEXT,
    segments_acked INTEGER NOT NULL, segments_executed INTEGER NOT NULL);
CREATE TABLE faults (t REAL NOT NULL, cycle_id INTEGER REFERENCES cycles(id), state TEXT NOT NULL,
    code TEXT NOT NULL, message TEXT NOT NULL);
INSERT INTO cycles (id, started_at, outcome, ended_at) VALUES (1, 1.0, 'completed', 2.0);
"""
# Schema 3: the plan and job JSON in the cycles' own rows.
SCHEMA_3 = """
CREATE TABLE cycles (id INTEGER PRIMARY KEY, started_at REAL NOT NULL, ended_at REAL,
    outcome TEXT NOT NULL DEFAULT 'running', bundle_path TEXT, plan_json TEXT, job_json TEXT,
    cut_started_at REAL, timing_json TEXT, fault_code TEXT, fault_message TEXT);
CREATE TABLE events (cycle_id INTEGER NOT NULL REFERENCES cycles(id), t REAL NOT NULL, state TEXT NOT NULL);
CREATE TABLE acks (cycle_id INTEGER NOT NULL REFERENCES cycles(id), t REAL NOT NULL, curve TEXT,
    segments_acked INTEGER NOT NULL, segments_executed INTEGER NOT NULL);
CREATE TABLE faults (t REAL NOT NULL, cycle_id INTEGER REFERENCES cycles(id), state TEXT NOT NULL,
    code TEXT NOT NULL, message TEXT NOT NULL);
CREATE TABLE resets (t REAL NOT NULL, fault_code TEXT, last_fault_rowid INTEGER);
"""


def test_a_journal_of_the_first_release_is_brought_up_to_date(tmp_path):
    import sqlite3

    from edge.cell.journal import SCHEMA_VERSION

    path = tmp_path / "j.sqlite"
    db = sqlite3.connect(path)
    db.executescript(SCHEMA_1)
    db.close()
    j = Journal(path)
    assert j.db.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
    assert j.counts() == (1, 0)
    c = j.begin_cycle("fixture_check")
    j.job(c, {"job_id": c})
    j.timing(c, {"vision_total": 1.0})  # before: 'no such column: timing_json', and the writer wedged for good
    j.complete(c)
    j.fault(None, "idle", "estop", "e-stop")
    j.reset("estop")
    assert j.counts() == (2, 0) and j.unreset_fault() is None
    j.close()
    assert Journal(path).counts() == (2, 0)  # opened again: nothing to migrate


@pytest.mark.parametrize("make, why", [
    (lambda db: db.execute("PRAGMA user_version = 99"), "newer than this release"),
    (lambda db: db.execute("CREATE TABLE recipes (name TEXT)"), "not this cell's journal"),
    (lambda db: db.executescript("CREATE TABLE cycles (id INTEGER PRIMARY KEY); PRAGMA user_version = 3;"),
     "lacks"),
])
def test_a_file_that_is_not_a_journal_this_release_can_write_is_refused(tmp_path, make, why):
    import sqlite3

    from edge.cell.journal import JournalUnusable

    path = tmp_path / "j.sqlite"
    db = sqlite3.connect(path)
    make(db)
    db.commit()
    db.close()
    before = path.read_bytes()
    with pytest.raises(JournalUnusable, match=why):
        Journal(path)
    assert path.read_bytes() == before  # left as it was, for a person to look at


def test_old_cycles_plan_and_job_json_are_dropped_and_the_file_levels_off(tmp_path):
    j = Journal(tmp_path / "j.sqlite")
    big = {"job_id": 0, "curves": [{"curve": "G1", "segments": [[1.0, 2.0, 3.0]] * 4000}]}
    sizes, used = [], []
    for k in range(60):
        c = j.begin_cycle("fixture_check")
        j.state(c, "cut_G1")
        j.job(c, {**big, "job_id": c}, {"ok": True, "pad": "x" * 50_000})
        j.ack(c, "G1", 10, 9)
        j.complete(c)
        j.forget_old_json(10)
        sizes.append((tmp_path / "j.sqlite").stat().st_size + (tmp_path / "j.sqlite-wal").stat().st_size)
        if k in (19, 59):
            used.append(j.db.execute("SELECT page_count - freelist_count FROM pragma_page_count(), "
                                     "pragma_freelist_count()").fetchone()[0])
    rows = j.cycles()
    assert [r["id"] for r in rows if r["job_json"]] == list(range(51, 61))  # the newest ten
    assert all(r["plan_json"] is None for r in rows[:50])
    old = rows[0]
    assert old["outcome"] == "completed" and old["cut_started_at"] and j.acks(old["id"])[0][1:] == ("G1", 10, 9)
    assert [s for _, s in j.events(old["id"])] == ["fixture_check", "cut_G1"]
    assert 51 in j.cut_job_ids() and 1 in j.cut_job_ids()  # a job's id stays known after its JSON is gone
    j.db.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    settled = (tmp_path / "j.sqlite").stat().st_size
    assert settled < 1.3 * sizes[15] and settled < 25 * 150_000, (settled, sizes[15])  # before: 60 cycles' worth
    # the pages in use level off: 40 more cycles add their states and acks, not a page each (a row's JSON set to
    # NULL in place left its table page behind, 3-4 kB a cycle for ever)
    assert used[1] - used[0] < 15, used


def test_a_journal_of_schema_3_keeps_its_json_in_rows_of_their_own(tmp_path):
    import sqlite3

    from edge.cell.journal import SCHEMA_VERSION

    path = tmp_path / "j.sqlite"
    db = sqlite3.connect(path)
    db.executescript(SCHEMA_3)
    db.execute("INSERT INTO cycles (id, started_at, outcome, plan_json, job_json, cut_started_at) "
               "VALUES (1, 1.0, 'completed', '{\"ok\": true}', '{\"job_id\": 1}', 2.0)")
    db.execute("PRAGMA user_version = 3")
    db.commit()
    db.close()
    j = Journal(path)
    assert j.db.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
    row = j.cycles()[0]
    assert row["plan_json"] == '{"ok": true}' and row["job_json"] == '{"job_id": 1}' and row["outcome"] == "completed"
    assert j.db.execute("SELECT plan_json, job_json FROM cycles").fetchone() == (None, None)
    assert j.cut_job_ids() == {1}
    j.close()



def _schema_3_journal(path, cycles: int, pad: int) -> None:
    import sqlite3

    db = sqlite3.connect(path)
    db.executescript(SCHEMA_3)
    for k in range(1, cycles + 1):
        db.execute("INSERT INTO cycles (id, started_at, outcome, plan_json, job_json) VALUES (?, 1.0, 'completed', ?, ?)",
                   (k, '{"pad": "%s", "k": %d}' % ("p" * pad, k), '{"job_id": %d}' % k))
    db.execute("PRAGMA user_version = 3")
    db.commit()
    db.close()


def test_moving_schema_3s_json_grows_the_file_by_about_a_batch_not_by_all_of_it(tmp_path, monkeypatch):
    """A journal on a nearly full disk must still upgrade: the JSON moves a batch at a time."""
    from edge.cell import journal as journal_mod

    monkeypatch.setattr(journal_mod, "MIGRATE_BATCH_CYCLES", 5)
    path = tmp_path / "j.sqlite"
    _schema_3_journal(path, cycles=200, pad=50_000)  # 10 MB of JSON, 250 kB a batch
    before = path.stat().st_size
    j = Journal(path)
    wal = tmp_path / "j.sqlite-wal"
    grown = path.stat().st_size + (wal.stat().st_size if wal.exists() else 0) - before
    assert grown < 2_000_000, f"grew {grown / 1e6:.1f} MB moving {before / 1e6:.1f} MB"  # before: about 2 x 10 MB
    rows = j.cycles()
    assert len(rows) == 200 and all(r["job_json"] == '{"job_id": %d}' % r["id"] for r in rows)
    assert all(r["plan_json"].endswith('"k": %d}' % r["id"]) for r in rows)


def test_an_upgrade_cut_short_is_taken_up_at_the_next_open(tmp_path, monkeypatch):
    import sqlite3

    from edge.cell import journal as journal_mod

    monkeypatch.setattr(journal_mod, "MIGRATE_BATCH_CYCLES", 4)
    path = tmp_path / "j.sqlite"
    _schema_3_journal(path, cycles=30, pad=100)
    calls = {"n": 0}
    real_tx = Journal._tx

    def killed_after_three(self):
        calls["n"] += 1
        if calls["n"] > 3:  # the schema's transaction and two batches committed, then systemd's timeout
            raise KeyboardInterrupt
        return real_tx(self)

    monkeypatch.setattr(Journal, "_tx", killed_after_three)
    with pytest.raises(KeyboardInterrupt):
        Journal(path)
    db = sqlite3.connect(path)
    assert db.execute("PRAGMA user_version").fetchone()[0] == 3  # not claimed done
    assert db.execute("SELECT COUNT(*) FROM cycle_json").fetchone()[0] == 8
    db.close()
    monkeypatch.setattr(Journal, "_tx", real_tx)
    j = Journal(path)
    assert j.db.execute("PRAGMA user_version").fetchone()[0] == journal_mod.SCHEMA_VERSION
    assert [r["job_json"] for r in j.cycles()] == ['{"job_id": %d}' % k for k in range(1, 31)]


def test_an_unversioned_file_with_another_programs_cycles_table_is_refused_untouched(tmp_path):
    import sqlite3

    from edge.cell.journal import JournalUnusable

    path = tmp_path / "j.sqlite"
    db = sqlite3.connect(path)
    db.execute("CREATE TABLE cycles (id INTEGER PRIMARY KEY, started_at REAL, outcome TEXT)")
    db.execute("INSERT INTO cycles VALUES (1, 1.0, 'ok')")
    db.commit()
    db.close()
    before = path.read_bytes()
    with pytest.raises(JournalUnusable, match="lacks"):  # before: OperationalError 'no such column: plan_json'
        Journal(path)
    assert path.read_bytes() == before


@pytest.mark.parametrize("version", [1, 2, -3])
def test_a_file_with_a_version_no_journal_ever_had_is_refused_untouched(tmp_path, version):
    import sqlite3

    from edge.cell.journal import JournalUnusable

    path = tmp_path / "j.sqlite"
    db = sqlite3.connect(path)
    db.execute("CREATE TABLE users (name TEXT)")
    db.execute("INSERT INTO users VALUES ('someone')")
    db.execute(f"PRAGMA user_version = {version}")
    db.commit()
    db.close()
    before = path.read_bytes()
    with pytest.raises(JournalUnusable, match="not this cell's journal"):  # before: made a journal, version 4
        Journal(path)
    assert path.read_bytes() == before


def test_every_cycles_json_is_moved_whatever_its_id_and_a_row_already_there_keeps_both(tmp_path, monkeypatch):
    import sqlite3

    from edge.cell import journal as journal_mod

    monkeypatch.setattr(journal_mod, "MIGRATE_BATCH_CYCLES", 2)
    path = tmp_path / "j.sqlite"
    ids = [-5, 0, 3, 1000, 2**62, 2**63 - 1]
    db = sqlite3.connect(path)
    db.executescript(SCHEMA_3)
    for k in ids:
        db.execute("INSERT INTO cycles (id, started_at, outcome, plan_json, job_json) VALUES (?, 1.0, 'completed', ?, ?)",
                   (k, '{"plan": %d}' % k, '{"job": %d}' % k))
    db.execute("CREATE TABLE cycle_json (cycle_id INTEGER PRIMARY KEY REFERENCES cycles(id), plan_json TEXT, job_json TEXT)")
    db.execute("INSERT INTO cycle_json VALUES (3, '{\"plan\": \"kept\"}', NULL)")  # an upgrade cut short, then edited
    db.execute("PRAGMA user_version = 3")
    db.commit()
    db.close()
    j = Journal(path)
    got = {r["id"]: (r["plan_json"], r["job_json"]) for r in j.cycles()}
    want = {k: ('{"plan": %d}' % k, '{"job": %d}' % k) for k in ids}
    want[3] = ('{"plan": "kept"}', '{"job": 3}')
    assert got == want  # before: the largest id's JSON stayed behind, and cycle 3's job was dropped
    assert j.db.execute("SELECT COUNT(*) FROM cycles WHERE plan_json IS NOT NULL OR job_json IS NOT NULL").fetchone()[0] == 0
