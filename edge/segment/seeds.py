"""Synthetic seeds the model has seen: evaluation must stay outside them."""

TRAIN_SEEDS = range(1_000_000, 2_000_000)  # training scenes (the recipe uses the first few thousand)
VAL_SEEDS = range(2_000_000, 2_001_000)  # validation during training
RESERVED = (TRAIN_SEEDS, VAL_SEEDS)


def overlaps_reserved(start: int, count: int) -> range | None:
    """The reserved range that [start, start + count) touches, if any."""
    for r in RESERVED:
        if start < r.stop and r.start < start + count:
            return r
    return None
