"""The cycle journal: one SQLite record per cycle, durable at every step.

WAL mode with ``synchronous=FULL``: every commit is on disk before the call
returns, so ``kill -9`` or a power loss loses nothing that was committed.
The daemon does not call these writes from its main loop: it hands them to
``JournalWriter`` (edge/cell/journal_writer.py), one thread, in order.
Each cycle row holds its bundle path, the plan result (JSON), the motion job
(JSON), the outcome and the fault; ``events`` holds the timestamp of every
state change, ``acks`` the MCU's acknowledgement progress per curve, and
``faults`` every fault (also those outside a cycle), ``resets`` every
operator reset that took the cell out of fault.

Outcomes: ``running`` (in progress), ``completed``, ``faulted``,
``interrupted`` (the process died during it; found at the next start).

``recover()`` at start closes what a crash left ``running``: a cycle that
had begun cutting is journalled as the fault ``unfinished_cycle`` in the
same commit (so a start that fails after it still starts in that fault); it
is never resumed. ``unreset_fault()`` gives the last fault that no reset
followed: a daemon stopped or killed while the cell was in fault starts in
fault again (``unreset_fault``), so a restart never stands in for the reset.

The schema carries its version (``PRAGMA user_version``): a journal of an
earlier release is brought up to date when opened, one of a later release
is refused (``JournalUnusable``), as is a file that is not such a journal.
"""

from __future__ import annotations

import json
import sqlite3
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

SCHEMA = """
CREATE TABLE IF NOT EXISTS cycles (
    id INTEGER PRIMARY KEY,
    started_at REAL NOT NULL,
    ended_at REAL,
    outcome TEXT NOT NULL DEFAULT 'running',
    bundle_path TEXT,
    plan_json TEXT,
    job_json TEXT,
    cut_started_at REAL,
    timing_json TEXT,
    fault_code TEXT,
    fault_message TEXT
);
CREATE TABLE IF NOT EXISTS events (
    cycle_id INTEGER NOT NULL REFERENCES cycles(id),
    t REAL NOT NULL,
    state TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS acks (
    cycle_id INTEGER NOT NULL REFERENCES cycles(id),
    t REAL NOT NULL,
    curve TEXT,
    segments_acked INTEGER NOT NULL,
    segments_executed INTEGER NOT NULL
);
CREATE TABLE IF NOT EXISTS faults (
    t REAL NOT NULL,
    cycle_id INTEGER REFERENCES cycles(id),
    state TEXT NOT NULL,
    code TEXT NOT NULL,
    message TEXT NOT NULL
);
-- a cycle's plan and job, about 100 kB: in rows of their own, so that deleting an old cycle's (retention)
-- frees whole pages for the next ones (cycles.plan_json and job_json stay empty from schema 4 on)
CREATE TABLE IF NOT EXISTS cycle_json (
    cycle_id INTEGER PRIMARY KEY REFERENCES cycles(id),
    plan_json TEXT,
    job_json TEXT
);
CREATE TABLE IF NOT EXISTS resets (
    t REAL NOT NULL,
    fault_code TEXT,
    last_fault_rowid INTEGER  -- the newest fault this reset cleared (faults' rowid: no clock to trust)
);
"""
SCHEMA_VERSION = 4  # 1: no cycles.timing_json; 2: no resets table (both unversioned: user_version 0);
# 3: the plan and job JSON in the cycles' own rows
MIGRATE_BATCH_CYCLES = 20  # about 2 MB of JSON a transaction, moving schema 3's JSON
SINCE = {"cycle_json": 4}  # tables an earlier version lacks, the version that added them
COLUMNS = {
    "cycles": {"id", "started_at", "ended_at", "outcome", "bundle_path", "plan_json", "job_json",
               "cut_started_at", "timing_json", "fault_code", "fault_message"},
    "events": {"cycle_id", "t", "state"},
    "acks": {"cycle_id", "t", "curve", "segments_acked", "segments_executed"},
    "faults": {"t", "cycle_id", "state", "code", "message"},
    "resets": {"t", "fault_code", "last_fault_rowid"},
    "cycle_json": {"cycle_id", "plan_json", "job_json"},
}


# what cycles() reads from the cycles table: all but its legacy JSON columns, empty from schema 4 on
CYCLE_FIELDS = tuple(sorted(COLUMNS["cycles"] - COLUMNS["cycle_json"]))


class JournalUnusable(Exception):
    """The file is not a journal this release can write (a newer schema, another database)."""


def check_readable(path: str | Path) -> None:
    """JournalUnusable for what opening the journal at ``path`` would refuse (not a database, damaged, of a
    later release, another program's), found without writing: no lock, no -shm, no WAL replayed
    (``immutable``), so a crash's WAL is not looked at. Nothing there is no refusal: a first start makes it."""
    p = Path(path)
    if not p.exists():
        return
    db = sqlite3.connect(f"{p.resolve().as_uri()}?immutable=1", uri=True)
    try:
        verdict = db.execute("PRAGMA quick_check").fetchone()[0]
        if verdict != "ok":
            raise JournalUnusable(f"damaged (quick_check: {verdict})")
        refuse_foreign(db)
    finally:
        db.close()


def refuse_foreign(db: sqlite3.Connection) -> tuple[int, set[str]]:
    """The schema version and tables, or JournalUnusable for a file this release must not write."""
    version = int(db.execute("PRAGMA user_version").fetchone()[0])
    tables = {r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
    if version > SCHEMA_VERSION:
        raise JournalUnusable(f"schema version {version} is newer than this release's ({SCHEMA_VERSION})")
    if version < 0 or 0 < version < 3:  # schemas 1 and 2 were unversioned: another program's number
        raise JournalUnusable(f"schema version {version} was never a journal's: not this cell's journal")
    if version == 0 and tables and "cycles" not in tables:
        raise JournalUnusable(f"holds tables {', '.join(sorted(tables))}: not this cell's journal")
    if version >= 3:  # versioned: its tables must be the ones that version made
        _check_columns(db, version)
    elif tables:  # unversioned (schemas 1 and 2): the tables it has must be this journal's, less timing_json
        for table in tables & COLUMNS.keys():
            _check_table(db, table, COLUMNS[table] - {"timing_json"})
    return version, tables


def _columns(db: sqlite3.Connection, table: str) -> set[str]:
    return {r[1] for r in db.execute(f"PRAGMA table_info({table})")}


def _check_columns(db: sqlite3.Connection, version: int = SCHEMA_VERSION) -> None:
    for table, want in COLUMNS.items():
        if SINCE.get(table, 0) > version:
            continue
        _check_table(db, table, want)


def _check_table(db: sqlite3.Connection, table: str, want: set[str]) -> None:
    missing = want - _columns(db, table)
    if missing:
        raise JournalUnusable(f"table {table} lacks {', '.join(sorted(missing))}: not this cell's journal")


@dataclass(frozen=True)
class Interrupted:
    cycle_id: int
    had_cut: bool
    last_state: str | None


def unfinished_message(c: Interrupted) -> str:
    return (f"cycle {c.cycle_id} was interrupted in {c.last_state} after cutting began; "
            "check the table, then press reset")


class Journal:
    def __init__(self, path: str | Path, clock=time.time, busy_timeout_s: float = 5.0):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.clock = clock
        # autocommit mode: each statement below is its own durable transaction
        self.db = sqlite3.connect(self.path, isolation_level=None, check_same_thread=False, timeout=busy_timeout_s)
        try:
            version, tables = refuse_foreign(self.db)  # before WAL, which rewrites the file's header
            self.db.execute("PRAGMA journal_mode=WAL")
            self.db.execute("PRAGMA synchronous=FULL")
            self.db.execute("PRAGMA foreign_keys=ON")
            self._migrate(version, tables)
        except BaseException:
            self.db.close()
            raise

    def _migrate(self, version: int, tables: set[str]) -> None:
        """Create or bring the schema up to SCHEMA_VERSION; the version is set last, so an upgrade cut short
        (a kill, systemd's start timeout, a full disk) is taken up again at the next open."""
        if version == SCHEMA_VERSION:
            return
        with self._tx():
            if "cycles" in tables and "timing_json" not in _columns(self.db, "cycles"):
                self.db.execute("ALTER TABLE cycles ADD COLUMN timing_json TEXT")
            for statement in SCHEMA.split(";"):
                if statement.strip():
                    self.db.execute(statement)
            _check_columns(self.db)  # before any row is read: another program's table is refused, not half-read
        if "cycles" in tables:
            self._move_json_rows()
        self.db.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")

    def _move_json_rows(self) -> None:
        """Earlier versions' JSON (cycles.plan_json, job_json) into cycle_json, newest first, a batch per
        transaction with the WAL checkpointed after each: a batch's rows freed in cycles are the next
        batch's pages, so the file and its WAL grow by about one batch, not by the whole journal's JSON."""
        below = None  # the batches walk down the ids: no batch reads a row an earlier one emptied
        while True:
            ids = [r[0] for r in self.db.execute(
                "SELECT id FROM cycles WHERE (plan_json IS NOT NULL OR job_json IS NOT NULL) AND (? IS NULL OR id < ?) "
                f"ORDER BY id DESC LIMIT {MIGRATE_BATCH_CYCLES}", (below, below))]
            if not ids:
                return
            below = ids[-1]
            marks = ",".join("?" * len(ids))
            with self._tx():  # a row already there keeps what it holds and gains what it lacks
                self.db.execute("INSERT INTO cycle_json SELECT id, plan_json, job_json FROM cycles "
                                f"WHERE id IN ({marks}) ON CONFLICT(cycle_id) DO UPDATE SET "
                                "plan_json = COALESCE(cycle_json.plan_json, excluded.plan_json), "
                                "job_json = COALESCE(cycle_json.job_json, excluded.job_json)", ids)
                self.db.execute(f"UPDATE cycles SET plan_json = NULL, job_json = NULL WHERE id IN ({marks})", ids)
            self.db.execute("PRAGMA wal_checkpoint(TRUNCATE)")

    def close(self) -> None:
        self.db.close()

    @contextmanager
    def _tx(self):
        """Several statements as one durable transaction."""
        self.db.execute("BEGIN IMMEDIATE")
        try:
            yield
        except BaseException:
            self.db.execute("ROLLBACK")
            raise
        self.db.execute("COMMIT")

    # ------------------------------------------------------------ writing

    def next_cycle_id(self) -> int:
        return int(self.db.execute("SELECT COALESCE(MAX(id), 0) + 1 FROM cycles").fetchone()[0])

    def begin_cycle(self, state: str, cycle_id: int | None = None) -> int:
        t = self.clock()
        with self._tx():
            cur = self.db.execute("INSERT INTO cycles (id, started_at) VALUES (?, ?)", (cycle_id, t))
            cycle_id = int(cur.lastrowid)
            self.db.execute("INSERT INTO events VALUES (?, ?, ?)", (cycle_id, t, state))
        return cycle_id

    def state(self, cycle_id: int, state: str) -> None:
        self.db.execute("INSERT INTO events VALUES (?, ?, ?)", (cycle_id, self.clock(), state))

    def bundle(self, cycle_id: int, path: str) -> None:
        self.db.execute("UPDATE cycles SET bundle_path = ? WHERE id = ?", (path, cycle_id))

    def plan(self, cycle_id: int, plan_result: dict[str, Any]) -> None:
        self._set_json(cycle_id, "plan_json", json.dumps(plan_result))

    def _set_json(self, cycle_id: int, column: str, text: str) -> None:
        assert column in ("plan_json", "job_json")
        self.db.execute(f"INSERT INTO cycle_json (cycle_id, {column}) VALUES (?, ?) "
                        f"ON CONFLICT (cycle_id) DO UPDATE SET {column} = excluded.{column}", (cycle_id, text))

    def job(self, cycle_id: int, job_json: dict[str, Any] | str, plan_json: dict[str, Any] | str | None = None) -> None:
        """Written before the job is sent (with the plan, in one commit): the cut counts as begun from here."""
        as_text = (lambda v: v if isinstance(v, str) else json.dumps(v))
        with self._tx():
            if plan_json is not None:
                self._set_json(cycle_id, "plan_json", as_text(plan_json))
            self._set_json(cycle_id, "job_json", as_text(job_json))
            self.db.execute("UPDATE cycles SET cut_started_at = ? WHERE id = ?", (self.clock(), cycle_id))

    def timing(self, cycle_id: int, timing_ms: dict[str, float]) -> None:
        self.db.execute("UPDATE cycles SET timing_json = ? WHERE id = ?", (json.dumps(timing_ms), cycle_id))

    def ack(self, cycle_id: int, curve: str | None, segments_acked: int, segments_executed: int) -> None:
        self.db.execute("INSERT INTO acks VALUES (?, ?, ?, ?, ?)",
                        (cycle_id, self.clock(), curve, segments_acked, segments_executed))

    def complete(self, cycle_id: int) -> None:
        self.db.execute("UPDATE cycles SET outcome = 'completed', ended_at = ? WHERE id = ?", (self.clock(), cycle_id))

    def fault(self, cycle_id: int | None, state: str, code: str, message: str) -> None:
        t = self.clock()
        with self._tx():
            self.db.execute("INSERT INTO faults VALUES (?, ?, ?, ?, ?)", (t, cycle_id, state, code, message))
            if cycle_id is not None:
                self.db.execute("UPDATE cycles SET outcome = 'faulted', ended_at = ?, fault_code = ?, fault_message = ? "
                                "WHERE id = ? AND outcome = 'running'", (t, code, message, cycle_id))

    def forget_old_json(self, keep_cycles: int) -> int:
        """Drop the plan and job JSON (about 100 kB a cycle, all but all of the journal's growth) of every cycle
        but the newest ``keep_cycles``, as bundle retention drops their images; each cycle keeps its row
        (outcome, times, fault), its states and its acks. The JSON's rows are deleted whole, so SQLite reuses
        their pages and the file levels off. The number of cycles dropped."""
        cur = self.db.execute("DELETE FROM cycle_json WHERE cycle_id <= (SELECT MAX(id) FROM cycles) - ?",
                              (keep_cycles,))
        return cur.rowcount

    def reset(self, fault_code: str | None) -> None:
        """The operator's reset took the cell out of fault: every fault journalled so far is cleared."""
        self.db.execute("INSERT INTO resets VALUES (?, ?, (SELECT MAX(rowid) FROM faults))", (self.clock(), fault_code))

    # ------------------------------------------------------------ start-up

    def recover(self) -> list[Interrupted]:
        """Mark cycles left running by a crash as interrupted; return them (oldest first).

        A cycle that had begun cutting gets its fault row, ``unfinished_cycle`` (state ``startup``),
        in the same commit: the latch then holds whatever stops this start."""
        out = []
        with self._tx():
            rows = self.db.execute("SELECT id, cut_started_at FROM cycles WHERE outcome = 'running' ORDER BY id").fetchall()
            for cycle_id, cut_started in rows:
                last = self.db.execute("SELECT state FROM events WHERE cycle_id = ? ORDER BY rowid DESC LIMIT 1",
                                       (cycle_id,)).fetchone()
                c = Interrupted(cycle_id, cut_started is not None, last[0] if last else None)
                t = self.clock()
                self.db.execute("UPDATE cycles SET outcome = 'interrupted', ended_at = ? WHERE id = ?", (t, cycle_id))
                if c.had_cut:
                    self.db.execute("INSERT INTO faults VALUES (?, ?, 'startup', 'unfinished_cycle', ?)",
                                    (t, cycle_id, unfinished_message(c)))
                out.append(c)
        return out

    def unreset_fault(self) -> dict[str, Any] | None:
        """The newest fault that no operator reset followed (a row of ``faults``), or None."""
        cur = self.db.execute("SELECT * FROM faults WHERE rowid > (SELECT COALESCE(MAX(last_fault_rowid), 0) FROM resets) "
                              "ORDER BY rowid DESC LIMIT 1")
        row = cur.fetchone()
        return dict(zip([d[0] for d in cur.description], row)) if row else None

    def cut_job_ids(self) -> set[int]:
        """Cycles whose job was journalled (sent or about to be): the only jobs an MCU may be running."""
        return {r[0] for r in self.db.execute("SELECT id FROM cycles WHERE cut_started_at IS NOT NULL")}

    # ------------------------------------------------------------ reading (tests, simulate, bench)

    def cycles(self) -> list[dict[str, Any]]:
        own = ", ".join(f"c.{k}" for k in CYCLE_FIELDS)
        cur = self.db.execute(f"SELECT {own}, j.plan_json, j.job_json FROM cycles c "
                              "LEFT JOIN cycle_json j ON j.cycle_id = c.id ORDER BY c.id")
        names = [d[0] for d in cur.description]
        return [dict(zip(names, row)) for row in cur.fetchall()]

    def events(self, cycle_id: int) -> list[tuple[float, str]]:
        return self.db.execute("SELECT t, state FROM events WHERE cycle_id = ? ORDER BY rowid", (cycle_id,)).fetchall()

    def acks(self, cycle_id: int) -> list[tuple[float, str | None, int, int]]:
        return self.db.execute("SELECT t, curve, segments_acked, segments_executed FROM acks WHERE cycle_id = ? "
                               "ORDER BY rowid", (cycle_id,)).fetchall()

    def faults(self) -> list[dict[str, Any]]:
        cur = self.db.execute("SELECT * FROM faults ORDER BY rowid")
        names = [d[0] for d in cur.description]
        return [dict(zip(names, row)) for row in cur.fetchall()]

    def counts(self) -> tuple[int, int]:
        completed = self.db.execute("SELECT COUNT(*) FROM cycles WHERE outcome = 'completed'").fetchone()[0]
        faulted = self.db.execute("SELECT COUNT(*) FROM cycles WHERE outcome IN ('faulted', 'interrupted')").fetchone()[0]
        return int(completed), int(faulted)

