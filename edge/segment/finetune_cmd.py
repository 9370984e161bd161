"""`edge finetune BUNDLE_DIR... --out DIR [--base MODEL] [--minutes N]`: adapt the model to a plant.

The work is ``training.finetune`` (torch, the ``train`` extra); this module
only checks that it can be imported, so the runtime never imports torch.
Exit 0 when the model was written, 1 when training failed, 2 for a bad
command line, bad bundles, or no torch.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
DEFAULT_BASE = REPO / "models" / "segment_sepunet.pt"  # the shipped model's weights
# training.losses.LOSSES's names, written out: this module must not import torch (tests/segment/test_losses.py)
LOSS_NAMES = ("ce_dice", "ce_lovasz", "ce_dice_ends")
FREEZE_NAMES = ("none", "bn", "low")  # training.train.FREEZE's, likewise


def _finetune_module():
    """training.finetune, or None with the reason printed."""
    if importlib.util.find_spec("torch") is None:
        print("edge finetune: needs torch, the `train` extra: pip install '.[train]' (torch 2.13.0, CPU is enough)",
              file=sys.stderr)
        return None
    if importlib.util.find_spec("training") is None and (REPO / "training" / "finetune.py").is_file():
        sys.path.insert(0, str(REPO))  # the checkout's training/ is not an installed package
    try:
        return importlib.import_module("training.finetune")
    except ModuleNotFoundError as exc:
        print(f"edge finetune: cannot import the training code ({exc}); run it from a checkout with the train extra",
              file=sys.stderr)
        return None


def register(p: argparse.ArgumentParser) -> None:
    p.add_argument("bundles", nargs="+", type=Path, metavar="BUNDLE_DIR", help="labelled bundles (truth/) from the plant")
    p.add_argument("--out", type=Path, required=True, help="folder for model.onnx, spine_strip.onnx, their .sha256 files, card.md")
    p.add_argument("--base", type=Path, default=DEFAULT_BASE, help="starting weights (.pt; default: the shipped model's)")
    p.add_argument("--minutes", type=float, default=18.5,
                   help="wall-clock budget of the training loop (the schedule follows it); the default leaves the scoring "
                        "and export inside 20 minutes on 2 cores; at most 1440 (a day)")
    p.add_argument("--test", nargs="*", type=Path, default=[], metavar="DIR",
                   help="more labelled bundles from the plant, never trained on, also scored before/after")
    p.add_argument("--note", default="", help="where the data came from, for the card")
    p.add_argument("--work", type=Path, help="keep checkpoints, the cache and the exports here (default: a temporary "
                                                       "folder); apart from --out, neither inside the other, and not an "
                                                       "earlier run's output nor the shipped models' folder")
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--batch", type=int, default=8)
    p.add_argument("--warmup", type=int, default=20)
    p.add_argument("--ema", type=float, default=0.99, help="EMA decay (shorter than the recipe's: a short run)")
    p.add_argument("--bn-batches", type=int, default=20,
                   help="batches for re-estimating BatchNorm (20 x 8 samples: enough for a few dozen bundles)")
    p.add_argument("--loss", default="ce_dice", choices=LOSS_NAMES,
                   help="training loss (training/losses.py; ce_dice_ends weighs the regions' ends)")
    # bn by default for its cost: a quarter more samples in the minutes, the same site figures as none at the
    # same seed (no statistics to learn from batches of 8, none to re-estimate at the end; models/README.md)
    p.add_argument("--freeze", default="bn", choices=FREEZE_NAMES,
                   help="keep from the base: none; bn (default) = the BatchNorm statistics; low = those and the first "
                        "two stages' weights (cheaper still, and worse at the spine's ends on the site captures)")
    p.add_argument("--strip-share", type=float, default=0.2,
                   help="share of --minutes for adapting the spine pass's strip network too (written beside the model "
                        "as spine_strip.onnx, for [segmenter] spine_model_path); 0 = the segment network alone")
    p.add_argument("--spine-end-mm", type=float, metavar="MM",
                   help="carry the spine's two ends on by MM along its axis with this model (edge/segment/spine_ends.py; "
                        "0 = never) instead of choosing the length on the training bundles (the default)")
    p.add_argument("--seed", type=int, default=20261218)
    p.add_argument("--threads", type=int, default=2)


def run(args: argparse.Namespace) -> int:
    ft = _finetune_module()
    if ft is None:
        return 2
    return int(ft.run(args))
