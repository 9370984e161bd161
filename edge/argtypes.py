"""argparse types that refuse what a command cannot use, so a typo exits 2 (usage) with the option named,
not a traceback (exit 1) or a refusal that reads like a failed run."""

from __future__ import annotations

import argparse
import math


def int_in(lo: int, hi: int | None = None):
    """An integer in [lo, hi] (no upper bound without hi)."""
    def parse(text: str) -> int:
        try:
            n = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if n < lo or (hi is not None and n > hi):
            raise argparse.ArgumentTypeError(f"must be {lo} or more, got {n}" if hi is None
                                             else f"must be {lo} to {hi}, got {n}")
        return n
    return parse


def finite(kind=float, lo: float | None = None):
    """A finite number (``kind``: float or int), at least ``lo`` when given (a NaN limit refuses nothing)."""
    def parse(text: str):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not math.isfinite(v) or (lo is not None and v < lo):
            raise argparse.ArgumentTypeError(f"must be a finite number{f' >= {lo:g}' if lo is not None else ''}, "
                                             f"got {text!r}")
        return v
    return parse


SEED = int_in(0)  # numpy's generators take no negative seed
