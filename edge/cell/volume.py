"""The state directory's disk: free space, and keeping the bundles within their bounds.

Every cycle writes its bundle (colour, depth, masks) and overlay under
``<state_dir>/bundles``; ``prune_bundles`` removes the oldest beyond
``journal.keep_cycles`` cycles or ``journal.max_bundle_mb`` MB (run at start and
after each cycle, off the main loop). ``Volume.free_mb()`` is what the cell checks at
start and before each cycle (fault ``disk_low`` below
``journal.min_free_mb``) and what the journal writer checks before each write.
``FileVolume`` is the simulated cell's disk: the free space is read from a
file the simulation writes, so a full disk can be simulated without filling
one.
"""

from __future__ import annotations

import re
import shutil
import time
from pathlib import Path

from edge.logs import get_logger

log = get_logger("edge.cell.volume")

CYCLE_RE = re.compile(r"^cycle_(\d+)")
# what a crash leaves of a cycle's bundle or overlay (edge.bundle.write_bundle, edge.files.write_bytes_atomic)
TEMP_RE = re.compile(r"^\.cycle_(\d+)[._].*\.tmp$")
STALE_TEMP_S = 600.0  # a write takes seconds: a temp file untouched this long is a crash's


class Volume:
    def __init__(self, path: str | Path):
        self.path = Path(path)

    def free_mb(self) -> float:
        p = self.path
        while not p.exists() and p != p.parent:  # the state dir may not exist yet: its volume does
            p = p.parent
        return shutil.disk_usage(p).free / 1e6


class FileVolume(Volume):
    def __init__(self, path: str | Path, free_file: str | Path):
        super().__init__(path)
        self.free_file = Path(free_file)

    def free_mb(self) -> float:
        try:
            return float(self.free_file.read_text().strip())
        except (OSError, ValueError):
            return super().free_mb()


def open_volume(state_dir: str | Path, free_mb_file: str = "") -> Volume:
    return FileVolume(state_dir, free_mb_file) if free_mb_file else Volume(state_dir)


def _size(p: Path) -> int:
    if p.is_file():
        return p.stat().st_size
    return sum(f.stat().st_size for f in p.rglob("*") if f.is_file())


def _age_s(p: Path) -> float:
    try:
        return time.time() - p.stat().st_mtime
    except OSError:
        return 0.0


def prune_bundles(root: str | Path, keep_cycles: int, max_mb: float, keep_ids: frozenset[int] = frozenset()) -> list[int]:
    """Remove the oldest cycles' bundles and overlays (never those in ``keep_ids``); the cycle ids removed."""
    root = Path(root)
    if not root.is_dir():
        return []
    by_cycle: dict[int, list[Path]] = {}
    stale = 0
    for p in root.iterdir():
        m = CYCLE_RE.match(p.name)
        if m:
            by_cycle.setdefault(int(m.group(1)), []).append(p)
            continue
        t = TEMP_RE.match(p.name)
        if t and int(t.group(1)) not in keep_ids and _age_s(p) > STALE_TEMP_S:
            if p.is_dir():
                shutil.rmtree(p, ignore_errors=True)
            else:
                p.unlink(missing_ok=True)
            stale += 1
    if stale:
        log.info("bundle_temps_removed", count=stale)
    ids = sorted(by_cycle)
    sizes = {i: sum(_size(p) for p in by_cycle[i]) for i in ids}
    total = sum(sizes.values())
    removed = []
    for i in ids:
        if len(ids) - len(removed) <= keep_cycles and total <= max_mb * 1e6:
            break
        if i in keep_ids:
            continue
        for p in by_cycle[i]:
            if p.is_dir():
                shutil.rmtree(p, ignore_errors=True)
            else:
                p.unlink(missing_ok=True)
        total -= sizes[i]
        removed.append(i)
    if removed:
        log.info("bundles_pruned", cycles=len(removed), oldest=removed[0], newest=removed[-1],
                 kept=len(ids) - len(removed), kept_mb=round(total / 1e6, 1))
    return removed
