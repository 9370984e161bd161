"""The journal's writes on one background thread, in order: the main loop never waits on an fsync.

Each write is queued and returns a ``Future`` (the plan step waits, tick by
tick, on the job's: the write-ahead commit before the job is sent). A write
that fails stays at the head of the queue and is retried every ``retry_s``,
so nothing queued is lost once the journal can be written again; meanwhile
``error`` holds the failure and the cell is in fault ``journal_failed``
(start and reset refused). A write waiting longer than ``stall_s`` (a disk
that hangs) counts as failed too. Below ``reserve_mb`` of free space on the
journal's volume a write is refused before SQLite is asked: the journal
fails cleanly instead of filling the disk.
"""

from __future__ import annotations

import collections
import threading
import time
from concurrent.futures import Future
from typing import Callable

from edge.errors import EdgeError
from edge.logs import get_logger

from .journal import Journal

log = get_logger("edge.cell.journal")


class JournalFull(EdgeError):
    pass


class JournalWriter:
    def __init__(self, journal: Journal, *, volume=None, reserve_mb: float = 0.0, retry_s: float = 1.0,
                 stall_s: float = 5.0, clock=time.monotonic):
        self.journal = journal
        self.volume = volume
        self.reserve_mb = reserve_mb
        self.retry_s = retry_s
        self.stall_s = stall_s
        self.clock = clock
        self._queue: collections.deque[tuple[Callable, tuple, Future, float]] = collections.deque()
        self._cv = threading.Condition()
        self._closing = False
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="journal-writer", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------ health (main loop)

    @property
    def error(self) -> str | None:
        """Why the journal cannot be written now; None while it can."""
        return self.behind(self.stall_s)

    def behind(self, limit_s: float) -> str | None:
        """``error``, with a write waiting longer than ``limit_s`` counted as one (a start asks more)."""
        with self._cv:
            err = self._error
            head_t = self._queue[0][3] if self._queue else None
        if err is not None:
            return f"{type(err).__name__}: {err}"
        if head_t is not None and self.clock() - head_t > limit_s:
            return f"a journal write has waited {self.clock() - head_t:.1f} s"
        return None

    def pending(self) -> int:
        with self._cv:
            return len(self._queue)

    # ------------------------------------------------------------ the writes

    def submit(self, fn: Callable, *args) -> Future:
        fut: Future = Future()
        with self._cv:
            self._queue.append((fn, args, fut, self.clock()))
            self._cv.notify()
        return fut

    def begin_cycle(self, cycle_id: int, state: str) -> Future:
        return self.submit(self.journal.begin_cycle, state, cycle_id)

    def state(self, cycle_id: int, state: str) -> Future:
        return self.submit(self.journal.state, cycle_id, state)

    def bundle(self, cycle_id: int, path: str) -> Future:
        return self.submit(self.journal.bundle, cycle_id, path)

    def plan(self, cycle_id: int, plan_result) -> Future:
        return self.submit(self.journal.plan, cycle_id, plan_result)

    def job(self, cycle_id: int, job_json, plan_json=None) -> Future:
        return self.submit(self.journal.job, cycle_id, job_json, plan_json)

    def timing(self, cycle_id: int, timing_ms: dict) -> Future:
        return self.submit(self.journal.timing, cycle_id, timing_ms)

    def ack(self, cycle_id: int, curve, segments_acked: int, segments_executed: int) -> Future:
        return self.submit(self.journal.ack, cycle_id, curve, segments_acked, segments_executed)

    def complete(self, cycle_id: int) -> Future:
        return self.submit(self.journal.complete, cycle_id)

    def fault(self, cycle_id, state: str, code: str, message: str) -> Future:
        return self.submit(self.journal.fault, cycle_id, state, code, message)

    def reset(self, fault_code: str | None) -> Future:
        return self.submit(self.journal.reset, fault_code)

    def forget_old_json(self, keep_cycles: int) -> Future:
        return self.submit(self.journal.forget_old_json, keep_cycles)

    # ------------------------------------------------------------ the thread

    def _check_space(self) -> None:
        if self.volume is None:
            return
        free = self.volume.free_mb()
        if free < self.reserve_mb:
            raise JournalFull("journal_failed", f"disk full: {free:.0f} MB free on the journal's volume, "
                              f"below journal.write_reserve_mb {self.reserve_mb:g}")

    def _run(self) -> None:
        while True:
            with self._cv:
                while not self._queue and not self._closing:
                    self._cv.wait()
                if not self._queue:
                    return
                fn, args, fut, _ = self._queue[0]
            try:
                self._check_space()
                result = fn(*args)
            except Exception as exc:  # noqa: BLE001 - kept, retried, reported through `error`
                with self._cv:
                    first = self._error is None
                    self._error = exc
                    if self._closing:
                        self._queue.clear()
                        if not fut.done():
                            fut.set_exception(exc)
                        return
                if first:
                    log.error("journal_write_failed", error=f"{type(exc).__name__}: {exc}", pending=self.pending())
                with self._cv:
                    self._cv.wait(self.retry_s)
                continue
            with self._cv:
                if self._queue:
                    self._queue.popleft()
                if self._error is not None:
                    log.info("journal_writable_again", pending=len(self._queue))
                self._error = None
            if not fut.done():
                fut.set_result(result)

    def close(self, timeout_s: float = 5.0) -> bool:
        """Write what is queued (up to ``timeout_s``), then stop; False if something was left unwritten."""
        end = self.clock() + timeout_s
        while self.pending() and self.clock() < end:  # a failing write is retried meanwhile, every retry_s
            time.sleep(0.01)
        with self._cv:
            self._closing = True
            left = len(self._queue)
            if left and self._error is not None:  # still failing at the deadline: lost, and each waiter told so
                gone = JournalFull("journal_failed", f"closed with {left} writes unwritten: {self._error}")
                head = self._queue.popleft()  # the writer's own: its last try finishes or fails it
                for _, _, fut, _ in self._queue:
                    if not fut.done():
                        fut.set_exception(gone)
                self._queue.clear()
                self._queue.append(head)
            self._cv.notify_all()
        self._thread.join(max(0.0, end - self.clock()) + 1.0)
        return left == 0
