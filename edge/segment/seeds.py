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


def outside_training(start: int, count: int) -> str | None:
    """Why training scenes [start, start + count) would leave the training seeds (and reach the
    validation or evaluation scenes), or None."""
    if count >= 1 and start in TRAIN_SEEDS and start + count - 1 in TRAIN_SEEDS:
        return None
    return (f"the scenes must lie in the training seeds {TRAIN_SEEDS.start}..{TRAIN_SEEDS.stop - 1} "
            f"(got {start}..{start + count - 1}): validation and evaluation scenes lie outside them")
