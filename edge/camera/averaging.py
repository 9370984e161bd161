"""Averaging of N raw depth frames into one: per-pixel mean of valid samples.

Pure function. Per pixel: the median of the valid (non-zero) samples, then
the mean of the valid samples within ``outlier_mm`` of that median, so that
flying pixels (mixed foreground/background returns at edges, multipath in the
concave inside of the carcass) do not bias the result. A pixel with fewer
than ``min_valid`` samples kept stays invalid (0): holes stay holes.

Why it is written this way: a plain ``np.nanmedian`` over a (10, 2160, 3840)
stack takes seconds. Here the N samples of a tile of pixels are sorted by a
sorting network of elementwise ``np.minimum``/``np.maximum`` in uint16
(invalid 0 sorts first), the median of the k valid samples is picked with a
few ``np.where`` (k >= c is just "sorted[N - c] > 0"), and the kept samples
are summed with ``where=`` masks. Tiles are sized to stay in the L2 cache
and are shared between threads (numpy releases the GIL in its loops).
"""

from __future__ import annotations

import os
import warnings
from concurrent.futures import ThreadPoolExecutor
from functools import lru_cache

import numpy as np

TILE_PX = 32768  # pixels per tile: ~1.2 MB of working set for N = 10
MAX_WORKERS = 2  # the cell PC's budget for this step


@lru_cache(maxsize=None)
def sorting_network(n: int) -> tuple[tuple[int, int], ...]:
    """Comparators (i, j), i < j, that sort n values ascending (min goes to i).

    Batcher's odd-even merge sort for the next power of two, with every
    comparator that touches a padding position dropped: padding is +inf and
    never moves, so those comparators are no-ops.
    """
    if n < 1:
        raise ValueError("n must be >= 1")
    p = 1
    while p < n:
        p *= 2
    pairs = []
    size = 1
    while size < p:
        k = size
        while k >= 1:
            for j in range(k % size, p - k, 2 * k):
                for i in range(min(k, p - j - k)):
                    a, b = i + j, i + j + k
                    if a // (2 * size) == b // (2 * size) and b < n:
                        pairs.append((a, b))
            k //= 2
        size *= 2
    return tuple(pairs)


def _check(frames: np.ndarray, min_valid: int, outlier_mm: float) -> np.ndarray:
    stack = np.asarray(frames)
    if stack.ndim != 3 or stack.shape[0] == 0:
        raise ValueError(f"frames must be (N, H, W) with N >= 1, got {stack.shape}")
    if isinstance(min_valid, bool) or not isinstance(min_valid, (int, np.integer)) or min_valid < 1:
        raise ValueError(f"min_valid must be an integer >= 1, got {min_valid!r}")
    if not np.isfinite(outlier_mm) or outlier_mm < 0:
        raise ValueError(f"outlier_mm must be a finite number >= 0, got {outlier_mm!r}")
    if stack.dtype != np.uint16:
        if stack.dtype.kind not in "iu":
            raise ValueError(f"frames must be integer millimetres (uint16), got {stack.dtype}")
        if stack.size and (stack.min() < 0 or stack.max() > 65535):
            raise ValueError("frames hold values outside 0..65535 mm")
        stack = stack.astype(np.uint16)
    if stack.shape[0] > 255:
        raise ValueError(f"at most 255 frames, got {stack.shape[0]}")
    return stack


def _selection_steps(n: int, m: int, which: str) -> tuple[int, list[tuple[int, int]]]:
    """How to pick sorted[idx(k)] for k valid samples, k in m..n.

    With zeros sorted first, the k valid samples sit at n-k .. n-1, so the
    lower median is at n-k+(k-1)//2 and the upper at n-k+k//2. Returns the
    index for k = m and the (indicator position n-c, new index) updates for
    each c > m where the index changes.
    """
    def idx(k: int) -> int:
        return n - k + ((k - 1) // 2 if which == "lo" else k // 2)

    steps = [(n - c, idx(c)) for c in range(m + 1, n + 1) if idx(c) != idx(c - 1)]
    return idx(m), steps


class _Tile:
    """Scratch buffers for one worker, reused across its tiles."""

    def __init__(self, n: int, size: int, wide_sum: bool):
        u16 = lambda: np.empty(size, np.uint16)  # noqa: E731
        f32 = lambda: np.empty(size, np.float32)  # noqa: E731
        self.s = [u16() for _ in range(n)]
        self.tmp, self.lo, self.hi, self.d = u16(), u16(), u16(), u16()
        self.lo_b, self.span = u16(), u16()
        self.mask = np.empty(size, bool)
        self.count = np.empty(size, np.uint8)
        self.total = np.empty(size, np.uint32 if wide_sum else np.uint16)
        self.f, self.g, self.h = f32(), f32(), f32()
        # min/max against a scalar take numpy's slow broadcast path
        self.one_f = np.ones(size, np.float32)
        self.zero_f = np.zeros(size, np.float32)
        self.max_f = np.full(size, 65535.0, np.float32)


def _pick(s: list[np.ndarray], start: int, steps, out: np.ndarray, d: np.ndarray, mask: np.ndarray) -> None:
    """out = s[idx(k)] per pixel, by uint16 arithmetic (wraps cancel exactly)."""
    np.copyto(out, s[start])
    for ind, k in steps:
        np.greater(s[ind], 0, out=mask)  # k >= c
        np.subtract(s[k], out, out=d)
        np.multiply(d, mask, out=d)
        np.add(out, d, out=out)


def _average_tile(src: np.ndarray, out: np.ndarray, buf: _Tile, m: int, outlier_mm: float) -> None:
    n, size = src.shape
    s = [b[:size] for b in buf.s]
    tmp = buf.tmp[:size]
    net = sorting_network(n)
    if not net:
        np.copyto(s[0], src[0])
    touched = set()
    for i, j in net:
        # the first comparator on a row reads the frame itself: no copy pass
        a = s[i] if i in touched else src[i]
        b = s[j] if j in touched else src[j]
        touched.update((i, j))
        np.minimum(a, b, out=tmp)
        np.maximum(a, b, out=s[j])
        s[i], tmp = tmp, s[i]

    mask, d = buf.mask[:size], buf.d[:size]
    lo, hi = buf.lo[:size], buf.hi[:size]
    lo_start, lo_steps = _selection_steps(n, m, "lo")
    hi_start, hi_steps = _selection_steps(n, m, "hi")
    _pick(s, lo_start, lo_steps, lo, d, mask)
    _pick(s, hi_start, hi_steps, hi, d, mask)

    # keep x when |x - (lo + hi)/2| <= outlier_mm: integer bounds lo_b and
    # span (how many values are admissible), so that the per-sample test is
    # one uint16 subtraction and compare: (x - lo_b) mod 2^16 < span.
    f, g, hf = buf.f[:size], buf.g[:size], buf.h[:size]
    one_f, zero_f, max_f = buf.one_f[:size], buf.zero_f[:size], buf.max_f[:size]
    np.copyto(f, lo)
    np.add(f, hi, out=f)
    np.multiply(f, np.float32(0.5), out=f)  # centre
    np.subtract(f, np.float32(outlier_mm), out=g)
    np.ceil(g, out=g)
    np.maximum(g, one_f, out=g)  # >= 1: an invalid 0 is never admissible
    np.add(f, np.float32(outlier_mm), out=hf)
    np.floor(hf, out=hf)
    np.minimum(hf, max_f, out=hf)
    np.subtract(hf, g, out=hf)
    np.add(hf, one_f, out=hf)
    np.maximum(hf, zero_f, out=hf)  # empty when no integer is close enough
    lo_b, span = buf.lo_b[:size], buf.span[:size]
    np.copyto(lo_b, g, casting="unsafe")
    np.copyto(span, hf, casting="unsafe")

    count, total = buf.count[:size], buf.total[:size]
    count.fill(0)
    total.fill(0)
    cview = mask.view(np.uint8)
    for j in range(n):
        np.subtract(s[j], lo_b, out=d)
        np.less(d, span, out=mask)
        np.add(count, cview, out=count)
        np.multiply(d, mask, out=d)
        np.add(total, d, out=total)

    # mean = lo_b + total / count, rounded like np.rint of the plain mean
    np.copyto(f, total)
    np.copyto(hf, count)
    np.maximum(hf, one_f, out=hf)
    np.divide(f, hf, out=f)
    np.add(f, g, out=f)
    np.rint(f, out=f)
    np.copyto(out, f, casting="unsafe")
    np.greater_equal(count, m, out=mask)
    np.multiply(out, mask, out=out)


def average_depth(frames: np.ndarray, min_valid: int = 5, outlier_mm: float = 25.0,
                  *, workers: int | None = None) -> np.ndarray:
    """frames (N, H, W) uint16 (0 = invalid) -> (H, W) uint16.

    A pixel is valid when at least min(min_valid, N) samples lie within
    ``outlier_mm`` of the median of its valid samples; its value is their
    mean, rounded to the millimetre. ``workers``: threads (default: up to 2).
    """
    stack = _check(frames, min_valid, outlier_mm)
    n, h, w = stack.shape
    m = min(int(min_valid), n)
    flat = stack.reshape(n, h * w)
    out = np.empty(h * w, np.uint16)
    tiles = [(a, min(a + TILE_PX, h * w)) for a in range(0, h * w, TILE_PX)]
    if workers is None:
        workers = min(MAX_WORKERS, os.cpu_count() or 1)
    workers = max(1, min(int(workers), len(tiles)))
    # the kept offsets from lo_b are < span <= 2*outlier_mm + 1: uint16 sums
    # suffice unless N times that could overflow
    wide_sum = n * (2 * float(outlier_mm) + 1) > 65535

    def run(part: list[tuple[int, int]]) -> None:
        buf = _Tile(n, TILE_PX if len(tiles) > 1 else h * w, wide_sum)
        for a, b in part:
            _average_tile(flat[:, a:b], out[a:b], buf, m, float(outlier_mm))

    if workers == 1:
        run(tiles)
    else:
        with ThreadPoolExecutor(workers, thread_name_prefix="depth-avg") as pool:
            list(pool.map(run, [tiles[i::workers] for i in range(workers)]))
    return out.reshape(h, w)


def average_depth_reference(frames: np.ndarray, min_valid: int = 5, outlier_mm: float = 25.0) -> np.ndarray:
    """The same definition written plainly with np.nanmedian (seconds at 4K).

    The specification the fast version is tested against, and the bench's
    baseline.
    """
    stack = _check(frames, min_valid, outlier_mm)
    data = stack.astype(np.float32)
    valid = stack > 0
    data[~valid] = np.nan
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN pixels: holes
        med = np.nanmedian(data, axis=0)
    keep = valid & (np.abs(data - med) <= np.float32(outlier_mm))
    count = keep.sum(axis=0)
    mean = np.where(keep, data, 0.0).sum(axis=0) / np.maximum(count, 1)
    return np.where(count >= min(min_valid, stack.shape[0]), np.rint(mean), 0).astype(np.uint16)
