"""Averaging of N raw depth frames into one: per-pixel mean of valid samples.

Pure function. Per pixel: the median of the valid (non-zero) samples, then
the mean of the valid samples within ``outlier_mm`` of that median, so that
flying pixels (mixed foreground/background returns at edges, multipath in the
concave inside of the carcass) do not bias the result. A pixel with fewer
than ``min_valid`` samples kept stays invalid (0): holes stay holes.

Why it is written this way: a plain ``np.nanmedian`` over a (10, 2160, 3840)
stack takes seconds (``average_depth_reference`` below, the definition the
fast version is tested against). Here the N samples of a tile of pixels are
sorted by a sorting network of elementwise ``np.minimum``/``np.maximum`` in
uint16 (invalid 0 sorts first; 29 comparators for N = 10, about half the
time), the median of the k valid samples is picked by uint16 min/max
(k >= c is just "sorted[N - c] > 0"), and the samples
within the bounds are counted and summed as offsets in uint16. Every step is
a whole-tile numpy call, with tiles sized to stay in the L2 cache; the cost
does not depend on the data. One thread by default: on the 2-core machine
this was measured on, numpy's tile-sized calls did not run in parallel in two
threads at all (the GIL hand-offs cost more than they gain), and the cell's
interlock loop shares the process (``workers=2`` is measured in
bench/capture.py).
"""

from __future__ import annotations

import math
import warnings
from concurrent.futures import ThreadPoolExecutor
from functools import lru_cache

import numpy as np

TILE_PX = 32768  # pixels per tile: ~2 MB of working set for N = 10, one core's L2


# The smallest known network for 10 inputs (29 comparators, 8 layers; Waksman
# 1969, as listed by Knuth, TAOCP 5.3.4) against Batcher's 32: the sort is
# about half of the averaging time, and N = 10 is the cell's frame count.
BEST_KNOWN = {
    10: ((0, 8), (1, 9), (2, 7), (3, 5), (4, 6), (0, 2), (1, 4), (5, 8), (7, 9), (0, 3), (2, 4),
         (5, 7), (6, 9), (0, 1), (3, 6), (8, 9), (1, 5), (2, 3), (4, 8), (6, 7), (1, 2), (3, 5),
         (4, 6), (7, 8), (2, 3), (4, 5), (6, 7), (3, 4), (5, 6)),
}


@lru_cache(maxsize=None)
def sorting_network(n: int) -> tuple[tuple[int, int], ...]:
    """Comparators (i, j), i < j, that sort n values ascending (min goes to i).

    A best known network where one is listed (``BEST_KNOWN``), otherwise
    Batcher's odd-even merge sort for the next power of two, with every
    comparator that touches a padding position dropped: padding is +inf and
    never moves, so those comparators are no-ops.
    """
    if n < 1:
        raise ValueError("n must be >= 1")
    if n in BEST_KNOWN:
        return BEST_KNOWN[n]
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


@lru_cache(maxsize=None)
def _selection_steps(n: int, m: int, which: str) -> tuple[int, tuple[tuple[int, int], ...]]:
    """How to pick sorted[idx(k)] for k valid samples, k in m..n.

    With zeros sorted first, the k valid samples sit at n-k .. n-1, so the
    lower median is at n-k+(k-1)//2 and the upper at n-k+k//2. Returns the
    index for k = m and the (indicator position n-c, new index) updates for
    each c > m where the index changes.
    """
    def idx(k: int) -> int:
        return n - k + ((k - 1) // 2 if which == "lo" else k // 2)

    steps = tuple((n - c, idx(c)) for c in range(m + 1, n + 1) if idx(c) != idx(c - 1))
    return idx(m), steps


class _Tile:
    """Scratch buffers for one worker, reused across its tiles."""

    def __init__(self, n: int, size: int, outlier_mm: float):
        self.rows = np.empty((n + 1, size), np.uint16)  # n sorted samples + the comparators' spare
        self.keep = np.empty((n, size), bool)
        self.lo, self.hi, self.d = (np.empty(size, np.uint16) for _ in range(3))
        self.lo_b, self.span, self.q = (np.empty(size, np.uint16) for _ in range(3))
        self.mask = np.empty(size, bool)
        self.count = np.empty(size, np.uint8)
        self.below = np.empty((n, size), np.uint16)
        self.rejected = np.empty(size, np.uint8)
        # offsets from lo_b are summed capped at span <= 2*floor(t) + 2:
        # uint16 sums suffice unless n of them could overflow
        wide = n * (2 * math.floor(outlier_mm) + 2) > 65535
        self.total = np.empty(size, np.uint32 if wide else np.uint16)
        self.back = np.empty(size, self.total.dtype)
        self.f = np.empty(size, np.float32)
        self.nonzero = np.empty(size, np.uint8)
        # min/max against a scalar take numpy's slow broadcast path: constant rows
        k0 = math.floor(outlier_mm)
        self.k0_plus_1 = np.full(size, k0 + 1, np.uint16)
        self.top_minus_k0 = np.full(size, 65535 - k0, np.uint16)
        self.one_u8 = np.ones(size, np.uint8)


def _pick(s: list[np.ndarray], start: int, steps, out: np.ndarray, below: np.ndarray, d: np.ndarray) -> None:
    """out = s[idx(k)] per pixel, as the minimum over c <= k of s[idx(c)].

    idx(c) falls as c grows, so over the c with k >= c the minimum is at c = k.
    k >= c is s[n-c] > 0, and then s[n-c] - 1 < s[idx(c)] (sorted), while an
    invalid s[n-c] - 1 wraps to 65535: max(s[idx(c)], below[n-c]) is s[idx(c)]
    where c counts and 65535 where it does not.
    """
    first = s[start]
    for ind, k in steps:
        np.maximum(s[k], below[ind], out=d)
        np.minimum(first, d, out=out)
        first = out
    if first is not out:
        np.copyto(out, first)


def _bounds(lo, hi, outlier_mm: float, buf: _Tile, size: int) -> tuple[np.ndarray, np.ndarray]:
    """Admissible samples x, |x - (lo + hi)/2| <= t, as lo_b <= x < lo_b + span, in uint16.

    With d = hi - lo (>= 0: sorted), base = lo + d//2 and r = d % 2 the centre
    is base + r/2. For frac(t) < 1/2: lo_b = base + r - K, hi_b = base + K;
    otherwise lo_b = base - K, hi_b = base + K + r (K = floor t). Saturated so
    that 1 <= lo_b (an invalid 0 is never admissible) and hi_b <= 65535.
    """
    k0 = math.floor(outlier_mm)
    low_frac = outlier_mm - k0 < 0.5
    d, q = buf.d[:size], buf.q[:size]
    lo_b, span = buf.lo_b[:size], buf.span[:size]
    np.subtract(hi, lo, out=d)
    np.right_shift(d, 1, out=q)
    np.bitwise_and(d, 1, out=d)  # d is now r
    np.add(q, lo, out=q)  # q = base
    hi_b = span  # computed in place, then turned into the span
    if low_frac:
        np.minimum(q, buf.top_minus_k0[:size], out=hi_b)
        np.add(q, d, out=q)
    else:
        np.add(q, d, out=hi_b)
        np.minimum(hi_b, buf.top_minus_k0[:size], out=hi_b)
    np.add(hi_b, k0, out=hi_b)
    np.maximum(q, buf.k0_plus_1[:size], out=lo_b)
    np.subtract(lo_b, k0, out=lo_b)
    # span = hi_b - lo_b + 1, but 0 where lo_b = hi_b + 1 (t < 1/2, no integer close enough)
    np.subtract(hi_b, lo_b, out=span)
    np.add(span, 1, out=span)
    return lo_b, span


@lru_cache(maxsize=None)
def _slots(n: int) -> tuple[tuple[int, ...], int]:
    """Which buffer row each wire (and the spare) starts in, so that the spare ends in row n.

    The network swaps the spare with a wire at every comparator; starting
    from this assignment the n sorted wires end up in rows 0..n-1 (in some
    order), so the rest of the averaging works on one contiguous (n, size)
    block and never on the spare.
    """
    wires, spare = list(range(n)), n
    for i, _ in sorting_network(n):
        wires[i], spare = spare, wires[i]
    start = list(range(n + 1))  # start[slot] = row; slot n is the spare
    if spare != n:
        start[spare], start[n] = n, spare
    return tuple(start[:n]), start[n]


def _average_tile(src: np.ndarray, out: np.ndarray, buf: _Tile, m: int, outlier_mm: float) -> None:
    n, size = src.shape
    block = buf.rows[:, :size]
    wire_rows, spare_row = _slots(n)
    s = [block[r] for r in wire_rows]
    tmp = block[spare_row]
    rows = block[:n]  # the sorted wires, once the network has run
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
    below = buf.below[:, :size]
    for p in sorted({ind for ind, _ in lo_steps + hi_steps}):
        np.subtract(s[p], 1, out=below[p])  # 0 wraps to 65535
    _pick(s, lo_start, lo_steps, lo, below, d)
    _pick(s, hi_start, hi_steps, hi, below, d)
    lo_b, span = _bounds(lo, hi, outlier_mm, buf, size)

    # every row at once (their order no longer matters)
    keep = buf.keep[:n, :size]
    np.subtract(rows, lo_b, out=rows)
    np.less(rows, span, out=keep)
    count, total = buf.count[:size], buf.total[:size]
    np.add.reduce(keep.view(np.uint8), axis=0, out=count)
    # sum min(offset, span): each rejected row adds exactly span, taken back
    # after (cheaper than masking every row)
    np.minimum(rows, span, out=rows)
    np.add.reduce(rows, axis=0, out=total)
    rejected, back = buf.rejected[:size], buf.back[:size]
    np.subtract(n, count, out=rejected)
    np.multiply(span, rejected, out=back, dtype=back.dtype)
    np.subtract(total, back, out=total)

    # mean = lo_b + total / count in float32 (exact integers in, one correctly
    # rounded division), rounded like np.rint of the plain mean; the casts
    # happen inside the ufunc loops, not as passes of their own
    f, nonzero = buf.f[:size], buf.nonzero[:size]
    np.maximum(count, buf.one_u8[:size], out=nonzero)
    np.divide(total, nonzero, out=f, dtype=np.float32)
    np.add(f, lo_b, out=f, dtype=np.float32)
    np.rint(f, out=out, casting="unsafe")
    np.greater_equal(count, m, out=mask)
    np.multiply(out, mask, out=out)


def average_depth(frames: np.ndarray, min_valid: int = 5, outlier_mm: float = 25.0,
                  *, workers: int = 1) -> np.ndarray:
    """frames (N, H, W) uint16 (0 = invalid) -> (H, W) uint16.

    A pixel is valid when at least min(min_valid, N) samples lie within
    ``outlier_mm`` of the median of its valid samples; its value is their
    mean, rounded to the millimetre (half to even). ``workers``: threads.
    """
    stack = _check(frames, min_valid, outlier_mm)
    n, h, w = stack.shape
    m = min(int(min_valid), n)
    flat = stack.reshape(n, h * w)
    out = np.empty(h * w, np.uint16)
    tiles = [(a, min(a + TILE_PX, h * w)) for a in range(0, h * w, TILE_PX)]
    workers = max(1, min(int(workers), len(tiles)))
    # beyond this every valid sample is admissible anyway; keeps the bounds in uint16
    t = min(float(outlier_mm), 65534.0)

    def run(part: list[tuple[int, int]]) -> None:
        buf = _Tile(n, TILE_PX if len(tiles) > 1 else h * w, t)
        for a, b in part:
            _average_tile(flat[:, a:b], out[a:b], buf, m, t)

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
