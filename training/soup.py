"""The mean of the weights of training runs of one network from one start (a "soup").

    python -m training.soup data/run_ft14/final.pt data/run_ft14b/final.pt --out models/segment_sepunet.pt

Two runs of the same recipe from the same weights differ where the scenes leave the network free;
their mean keeps what both learnt and halves what either made up. Every
floating tensor is averaged, BatchNorm's running statistics included; integer tensors (BatchNorm's
batch counters) are taken from the first run. Runs of different networks, or of different shapes,
are refused: their mean means nothing.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch


def mean_state(states: list[dict[str, torch.Tensor]]) -> dict[str, torch.Tensor]:
    """The element-wise mean of state dicts with the same keys and shapes (ValueError otherwise)."""
    if not states:
        raise ValueError("no weights to average")
    keys = list(states[0])
    for i, s in enumerate(states[1:], 1):
        if list(s) != keys:
            raise ValueError(f"run {i + 1} has other tensors than run 1")
        for k in keys:
            if s[k].shape != states[0][k].shape:
                raise ValueError(f"{k}: shape {tuple(s[k].shape)} in run {i + 1}, {tuple(states[0][k].shape)} in run 1")
    out = {}
    for k in keys:
        first = states[0][k]
        if first.is_floating_point():
            out[k] = torch.stack([s[k].to(torch.float64) for s in states]).mean(0).to(first.dtype)
        else:
            out[k] = first.clone()
    return out


def soup(paths: list[Path]) -> dict:
    """A checkpoint (as training.train writes them) holding the mean of the runs' weights."""
    ckpts = [torch.load(p, map_location="cpu", weights_only=True) for p in paths]
    networks = {c.get("network") for c in ckpts}
    if len(networks) != 1:
        raise ValueError(f"the runs are of different networks: {sorted(map(str, networks))}")
    return {"network": ckpts[0]["network"], "model": mean_state([c["model"] for c in ckpts]),
            "step": ckpts[0].get("step"), "chosen": "mean of " + ", ".join(str(p) for p in paths)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m training.soup", description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+", type=Path, help="checkpoints (final.pt) of runs of one network")
    p.add_argument("--out", type=Path, required=True)
    args = p.parse_args(argv)
    if len(args.runs) < 2:
        p.error("give two runs or more")
    try:
        ckpt = soup(args.runs)
    except (ValueError, KeyError, OSError) as exc:
        print(f"training.soup: {exc}", file=sys.stderr)
        return 2
    args.out.parent.mkdir(parents=True, exist_ok=True)
    torch.save(ckpt, args.out)
    print(f"wrote {args.out}: the mean of {len(args.runs)} runs of {ckpt['network']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
