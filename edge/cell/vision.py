"""The vision worker: capture, then masks, plan and motion job, off the main loop.

Each task runs in its own daemon thread (a hung camera cannot block the next
cycle's worker); the main loop asks ``done()`` each tick and takes
``result()`` once. ``cancel()`` forgets the running task: its result is
dropped when it arrives (the cycle faulted meanwhile). The plan step
serialises the plan and the job to JSON here, so the main loop only hands
them to the journal.
"""

from __future__ import annotations

import json
import threading
import time
import weakref
from concurrent.futures import Future
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from edge.config import CellConfig
from edge.errors import EdgeError
from edge.files import write_bytes_atomic

from . import devices
from .jobtypes import job_to_json
from .motion import MotionError, plan_motion


_WORKERS: "weakref.WeakSet[threading.Thread]" = weakref.WeakSet()


def in_thread(fn: Callable, *args, name: str = "cell-work") -> Future:
    """``fn(*args)`` in a new daemon thread; its result or exception in the future."""
    fut: Future = Future()

    def run():
        fut.set_running_or_notify_cancel()
        try:
            fut.set_result(fn(*args))
        except BaseException as exc:  # noqa: BLE001 - handed to the main loop
            fut.set_exception(exc)

    t = threading.Thread(target=run, name=name, daemon=True)
    _WORKERS.add(t)
    t.start()
    return fut


def join_work(timeout_s: float) -> bool:
    """Wait up to ``timeout_s`` for the capture, plan and retention threads still running; True when none is.
    At exit: the interpreter's teardown under a thread still in native code (a PNG being written, the
    network running) aborts the process (SIGABRT) instead of exiting 0."""
    end = time.monotonic() + timeout_s
    for t in list(_WORKERS):
        t.join(max(0.0, end - time.monotonic()))
    return not any(t.is_alive() for t in list(_WORKERS))


@dataclass
class Vision:
    """What the plan step hands to the cut."""
    bundle: Any
    plan: Any
    plan_text: str
    job: Any
    job_text: str
    timing_ms: dict
    prepared: Any = None  # the job checked and encoded for the MCU link
    overlay: Any = None  # OverlayInputs: what the cycle's picture is drawn from


@dataclass(frozen=True)
class OverlayInputs:
    """What a cycle's overlay is drawn from; a plan that failed has no pixel plan, or one motion refused."""
    bundle: Any
    masks: Any
    pixel: Any
    error: str | None


class VisionWorker:
    def __init__(self, cfg: CellConfig, camera, masks: devices.MaskSource, log=None):
        self.cfg = cfg
        self.camera = camera
        self.masks = masks
        self.log = log
        self._work: Future | None = None

    def start_capture(self, cycle_id: int) -> None:
        self._work = in_thread(devices.capture, self.camera, self.cfg.bundle_root / f"cycle_{cycle_id:06d}")

    def start_plan(self, bundle, cycle_id: int, mcu_limits, prepare: Callable, start_mm=None) -> None:
        """``start_mm``: where the gantry stands (the MCU's last status): the job rises straight up from it."""
        self._work = in_thread(self._plan, bundle, cycle_id, mcu_limits, prepare, start_mm)

    def done(self) -> bool:
        if self._work is None:
            raise EdgeError("internal_error", "no vision task running")
        return self._work.done()

    def result(self):
        work, self._work = self._work, None
        return work.result()

    def cancel(self) -> None:
        self._work = None

    def _plan(self, bundle, cycle_id: int, mcu_limits, prepare: Callable, start_mm=None) -> Vision:
        from edge.result import error_to_json, plan_to_json
        t0 = time.perf_counter()
        timing: dict[str, float] = {}
        model = self.masks.model
        masks = plan = None
        try:
            masks = self.masks.masks_for(bundle)
            t1 = time.perf_counter()
            plan = devices.plan(bundle, masks)
            t2 = time.perf_counter()
            if start_mm is None:  # the first travel rises straight up from it: without it, no safe first move
                raise MotionError("motion_unsafe_travel", "the gantry's position is unknown (no status from the "
                                  "motion controller): no first move can be planned")
            job = plan_motion(plan.curves_mm, self.cfg.motion, cycle_id, mcu_limits=mcu_limits, start_mm=start_mm,
                              surface_top_mm=plan.surface_top_mm)
            prepared = prepare(job)
            t3 = time.perf_counter()
        except EdgeError as exc:
            timing["total"] = round((time.perf_counter() - t0) * 1000, 2)
            exc.plan_json = error_to_json(exc, str(bundle.path), timing, model)  # journalled by the main loop
            # a cycle that could not be planned is the one an operator most wants to see
            exc.overlay = OverlayInputs(bundle, masks, None if plan is None else plan.pixel, exc.code)
            raise
        timing.update(segment=round((t1 - t0) * 1000, 2), plan=round((t2 - t1) * 1000, 2),
                      motion=round((t3 - t2) * 1000, 2))
        return Vision(bundle, plan, json.dumps(plan_to_json(plan, str(bundle.path), timing, model)),
                      job, json.dumps(job_to_json(job)), timing, prepared, OverlayInputs(bundle, masks, plan.pixel, None))

    def write_overlay(self, what: OverlayInputs, cycle_id: int) -> None:
        """Drawn and written in the background; a failure is logged, never raised into the cycle."""
        try:
            in_thread(self._write_overlay, what, self.cfg.bundle_root / f"cycle_{cycle_id:06d}_overlay.png",
                      cycle_id, name="cell-overlay")
        except Exception as exc:  # noqa: BLE001 - no thread to be had: the picture is lost, the cycle is not
            self._overlay_failed(cycle_id, exc)

    def _write_overlay(self, what: OverlayInputs, path: Path, cycle_id: int) -> None:
        try:
            import cv2

            from edge.overlay import draw_plan
            img = draw_plan(what.bundle.color_bgr, what.pixel, what.masks, error=what.error)
            ok, png = cv2.imencode(".png", img)
            if not ok:
                raise OSError("the PNG encoder refused the picture")
            write_bytes_atomic(path, png.tobytes())
        except Exception as exc:  # noqa: BLE001 - a full disk or a bad picture costs the overlay only
            self._overlay_failed(cycle_id, exc)

    def _overlay_failed(self, cycle_id: int, exc: Exception) -> None:
        if self.log is not None:
            self.log.warning("overlay_write_failed", cycle=cycle_id, error=f"{type(exc).__name__}: {exc}")
