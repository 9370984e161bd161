"""Train the segmentation network on the pre-rendered cache (plain torch, CPU).

    python -m training.train --out data/run_sepunet            # the recipe (see models/README.md)
    python -m training.train --out data/run_sepunet --resume   # continue after an interruption
    python -m training.train --bundles DIR... --init models/segment_sepunet.pt --steps 400 --out data/ft
                                                               # fine-tune on labelled real captures

Every sample is a pure function of (seed, sample index), and the checkpoint
(``last.pt``, written atomically every ``--ckpt-every`` steps) holds the
model, EMA, optimiser and step, so a resumed run sees the same data as an
uninterrupted one.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Iterable

import numpy as np
import torch
from torch.nn import functional as F

from edge.segment.seeds import outside_training
from training import augment, data, losses, nets
from training.export import normalise

REPO = Path(__file__).resolve().parents[1]
# What --freeze keeps from --init: the statistics of every BatchNorm, and with "low" the weights of the
# named stages too (SepUNet's stem and enc2, at 1/2 and 1/4 of the input: most of a step's backward).
FREEZE = {"none": (), "bn": (), "low": ("stem", "enc2")}
LOW_RES = (384, 216)  # early-phase input: ~2x faster steps; the last phase runs at the runtime's 512x288


class Stream(torch.utils.data.Dataset):
    """Sample k = augmented view of a scene chosen by rng(seed, k)."""

    def __init__(self, caches: list[data.Cache], weights: list[float], seed: int, full_frac: float, length: int,
                 low_res_until: int = 0, randconv_share: float = 0.0):
        self.caches, self.seed, self.full_frac, self.length = caches, seed, full_frac, length
        self.randconv_share = randconv_share  # share of samples recoloured by augment.random_convolution
        self.low_res_until = low_res_until  # samples before this index are shrunk to LOW_RES (faster early steps)
        w = np.asarray(weights, float)
        self.weights = w / w.sum()

    def __len__(self) -> int:
        return self.length

    def __getitem__(self, k: int):
        rng = np.random.default_rng([self.seed, int(k)])
        cache = self.caches[int(rng.choice(len(self.caches), p=self.weights))]
        i = int(rng.integers(len(cache)))
        view = "full" if rng.random() < self.full_frac else "crop"
        img = np.asarray(cache.arrays[f"{view}_img"][i])
        lab = np.asarray(cache.arrays[f"{view}_lab"][i])
        img, lab = augment.sample(rng, img, lab, view)
        if self.randconv_share and rng.random() < self.randconv_share:  # no draw at 0: samples as before
            img = augment.random_convolution(rng, img)
        if k < self.low_res_until:
            img, lab = augment.shrink(img, lab, LOW_RES)
        return torch.from_numpy(img.transpose(2, 0, 1).copy()), torch.from_numpy(lab.astype(np.int64))


class Subset(torch.utils.data.Sampler):
    def __init__(self, start: int, stop: int):
        self.start, self.stop = start, stop

    def __iter__(self):
        return iter(range(self.start, self.stop))

    def __len__(self) -> int:
        return self.stop - self.start


@torch.no_grad()
def evaluate(model: torch.nn.Module, cache: data.Cache, seed: int = 7, count: int | None = None) -> dict[str, float]:
    """IoU of carcass/ribs/spine on the cache's crop views (geometry jitter only, no photometry)."""
    model.eval()
    n = len(cache) if count is None else min(count, len(cache))
    inter = np.zeros(4)
    union = np.zeros(4)
    for i in range(n):
        rng = np.random.default_rng([seed, i])
        img, lab = augment.sample(rng, np.asarray(cache.arrays["crop_img"][i]), np.asarray(cache.arrays["crop_lab"][i]), "crop", photo=False)
        x = normalise(torch.from_numpy(img.transpose(2, 0, 1).copy()).float()[None])
        up = F.interpolate(model(x), size=lab.shape, mode="bilinear", align_corners=False)
        pred = up.argmax(1)[0].numpy()
        for k, sel in ((1, lambda a: a != 0), (2, lambda a: a == 2), (3, lambda a: a == 3)):
            p, t = sel(pred), sel(lab)
            inter[k] += (p & t).sum()
            union[k] += (p | t).sum()
    model.train()
    return {name: float(inter[k] / max(union[k], 1)) for k, name in ((1, "carcass"), (2, "ribs"), (3, "spine"))}


class EMA:
    def __init__(self, model: torch.nn.Module, decay: float):
        self.decay = decay
        self.state = {k: v.detach().clone() for k, v in model.state_dict().items()}

    @torch.no_grad()
    def update(self, model: torch.nn.Module) -> None:
        for k, v in model.state_dict().items():
            if v.dtype.is_floating_point:  # lerp: a value that does not move (a frozen weight) stays exact
                self.state[k].lerp_(v.detach(), 1 - self.decay)
            else:
                self.state[k].copy_(v)


def lr_at(step: int, frac: float, peak: float, warmup: int) -> float:
    """Linear warm-up over ``warmup`` steps, then cosine to 2 % of the peak as ``frac`` (run progress) goes 0 -> 1."""
    if step < warmup:
        return peak * (step + 1) / warmup
    return peak * (0.02 + 0.98 * 0.5 * (1 + math.cos(math.pi * min(1.0, frac))))


def save_atomic(obj: dict, path: Path) -> None:
    tmp = path.with_suffix(".tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def parse(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, required=True, help="run folder (checkpoints, log, metrics)")
    p.add_argument("--network", default="sepunet", choices=sorted(nets.NETWORKS))
    p.add_argument("--cache-root", type=Path, default=REPO / "data" / "segment_cache")
    p.add_argument("--scenes", type=int, default=1000, help="synthetic training scenes (seeds from --scene-seed)")
    p.add_argument("--scene-seed", type=int, default=data.TRAIN_SEEDS.start)
    p.add_argument("--val-scenes", type=int, default=64)
    p.add_argument("--bundles", nargs="*", type=Path, default=[], help="bundle folders with truth/ (real captures) to train on")
    p.add_argument("--bundle-weight", type=float, default=0.5, help="share of samples from --bundles when mixed with synthetic")
    p.add_argument("--no-synth", action="store_true", help="train on --bundles only")
    p.add_argument("--init", type=Path, help="start from these weights (a checkpoint .pt)")
    p.add_argument("--steps", type=int, default=2000)
    p.add_argument("--batch", type=int, default=8)
    p.add_argument("--lr", type=float, default=4e-3)
    p.add_argument("--weight-decay", type=float, default=1e-4)
    p.add_argument("--loss", default="ce_dice", choices=tuple(losses.LOSSES),
                   help="ce_dice (every shipped round), ce_lovasz (the Lovasz IoU surrogate on body/ribs/spine) "
                        "or ce_dice_ends (ce_dice with the ribs' and spine's ends weighted)")
    p.add_argument("--warmup", type=int, default=100)
    p.add_argument("--ema", type=float, default=0.995)
    p.add_argument("--low-res-frac", type=float, default=0.5, help="share of steps (the first ones) at 384x216")
    p.add_argument("--full-frac", type=float, default=0.25, help="share of whole-frame (locate pass) views")
    p.add_argument("--randconv-share", type=float, default=0.0,
                   help="share of training samples recoloured by a random convolution (0: none)")
    p.add_argument("--seed", type=int, default=20261213)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--workers", type=int, default=1, help="data-loader processes")
    p.add_argument("--render-workers", type=int, default=2)
    p.add_argument("--ckpt-every", type=int, default=100)
    p.add_argument("--val-every", type=int, default=500)
    p.add_argument("--time-limit-s", type=float, default=0, help="stop (checkpointed, resumable) after this long; 0 = none")
    p.add_argument("--time-budget-s", type=float, default=0,
                   help="the schedule runs on wall-clock time and training stops after this long (comparisons, "
                        "edge finetune); --steps is then only an upper bound")
    p.add_argument("--resume", action="store_true")
    p.add_argument("--bn-batches", type=int, default=40, help="batches for re-estimating the EMA's BatchNorm statistics")
    p.add_argument("--freeze", default="none", choices=tuple(FREEZE),
                   help="none; bn: BatchNorm statistics kept from --init (their scale and shift still learn); low: bn "
                        "and the first two stages' weights fixed (no backward through the full-resolution layers)")
    p.add_argument("--finalise-only", action="store_true", help="skip training: pick and export the final weights from last.pt")
    p.add_argument("--export", type=Path, help="export the final EMA weights to this ONNX file")
    args = p.parse_args(argv)
    if not 0.0 <= args.randconv_share <= 1.0:
        p.error(f"--randconv-share: a share from 0 to 1, got {args.randconv_share}")
    outside = None if args.no_synth else outside_training(args.scene_seed, args.scenes)
    if outside:  # as training.strip: a run on the card's evaluation scenes would score itself
        p.error(f"--scene-seed: {outside}")
    return args


def main(argv: list[str] | None = None) -> int:
    return run(parse(argv))


def start_run(args: argparse.Namespace):
    """The run folder made, torch seeded and threaded as ``args`` say (out, seed, threads), the
    arguments logged; the log function (stdout and ``out/train.log``, time-stamped)."""
    args.out.mkdir(parents=True, exist_ok=True)
    logf = open(args.out / "train.log", "a", buffering=1)

    def log(msg: str) -> None:
        line = f"{time.strftime('%H:%M:%S')} {msg}"
        print(line, flush=True)
        logf.write(line + "\n")

    torch.manual_seed(args.seed)
    torch.set_num_threads(args.threads)
    log(f"args {vars(args)}")
    return log


def run(args: argparse.Namespace) -> int:
    """Train (or with --finalise-only pick the final weights) as ``args`` (from ``parse``) say; the exit status."""
    log = start_run(args)

    caches, weights = [], []
    if not args.no_synth:
        caches.append(data.build_cache(args.cache_root / f"train_{args.scene_seed}_{args.scenes}",
                                       data.synth_items(args.scene_seed, args.scenes), workers=args.render_workers, log=log))
        weights.append(1.0 - (args.bundle_weight if args.bundles else 0.0))
    if args.bundles:
        name = "bundles_" + hashlib.sha256("\n".join(str(b) for b in args.bundles).encode()).hexdigest()[:12]
        caches.append(data.build_cache(args.cache_root / name, data.bundle_items(args.bundles), workers=1, log=log))
        weights.append(args.bundle_weight if not args.no_synth else 1.0)
    if not caches:
        log("nothing to train on: give --bundles or drop --no-synth")
        return 2
    val = None
    if not args.no_synth and args.val_scenes > 0:
        val = data.build_cache(args.cache_root / f"val_{data.VAL_SEEDS.start}_{args.val_scenes}",
                               data.synth_items(data.VAL_SEEDS.start, args.val_scenes), workers=args.render_workers, log=log)
    elif args.bundles:
        val = caches[-1]

    if args.finalise_only:
        return finalise(args, caches, weights, val, log)
    model = nets.build(args.network).to(memory_format=torch.channels_last)
    if args.init:
        init = torch.load(args.init, map_location="cpu", weights_only=False)
        model.load_state_dict(init["model"])
        log(f"initialised from {args.init}")
    missing = [n for n in FREEZE[args.freeze] if not hasattr(model, n)]
    if missing:
        log(f"--freeze {args.freeze}: network {args.network} has no {', '.join(missing)}")
        return 2
    for name in FREEZE[args.freeze]:
        getattr(model, name).requires_grad_(False)
    opt = torch.optim.AdamW([q for q in model.parameters() if q.requires_grad], lr=args.lr, weight_decay=args.weight_decay)
    ema = EMA(model, args.ema)
    step = 0
    last = args.out / "last.pt"
    if args.resume and last.exists():
        ck = torch.load(last, map_location="cpu", weights_only=False)
        model.load_state_dict(ck["model"])
        opt.load_state_dict(ck["opt"])
        ema.state = ck["ema"]
        step = ck["step"]
        log(f"resumed at step {step}")
    log(f"network {args.network}: {nets.count_parameters(model)} parameters, loss {args.loss}")
    criterion = losses.by_name(args.loss)

    def checkpoint(final: bool = False) -> None:
        obj = {"network": args.network, "model": model.state_dict(), "ema": ema.state, "opt": opt.state_dict(),
               "step": step, "args": {k: str(v) for k, v in vars(args).items()}}
        save_atomic(obj, last)
        if final:
            save_atomic({"network": args.network, "model": ema.state, "step": step}, args.out / "final.pt")

    stream = Stream(caches, weights, args.seed, args.full_frac, args.steps * args.batch,
                    low_res_until=int(args.low_res_frac * args.steps) * args.batch,
                    randconv_share=args.randconv_share)
    loader = torch.utils.data.DataLoader(stream, batch_size=args.batch, sampler=Subset(step * args.batch, args.steps * args.batch),
                                         num_workers=args.workers, persistent_workers=False, prefetch_factor=4 if args.workers else None)
    t0 = time.monotonic()
    seen0 = step
    run_loss = None
    set_training(model, args.freeze)
    for img, lab in loader:
        for g in opt.param_groups:
            if args.time_budget_s:  # the clock, or the step cap where a fast machine reaches it first
                frac = max((time.monotonic() - t0) / args.time_budget_s, step / max(1, args.steps))
            else:
                frac = (step - args.warmup) / max(1, args.steps - args.warmup)
            g["lr"] = lr_at(step, frac, args.lr, args.warmup)
        x = normalise(img.float()).contiguous(memory_format=torch.channels_last)
        loss = criterion(model(x), lab)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        ema.update(model)
        step += 1
        run_loss = loss.item() if run_loss is None else 0.95 * run_loss + 0.05 * loss.item()
        if step % 25 == 0 or step == args.steps:
            el = time.monotonic() - t0
            rate = (step - seen0) * args.batch / el
            eta = (args.time_budget_s - el if args.time_budget_s else (args.steps - step) * args.batch / max(rate, 1e-9))
            log(f"step {step}/{args.steps} loss {run_loss:.4f} lr {opt.param_groups[0]['lr']:.2e} {rate:.1f} img/s eta {eta / 60:.1f} min")
        if step % args.ckpt_every == 0:
            checkpoint()
        if val is not None and (step % args.val_every == 0 or step == args.steps):
            probe = nets.build(args.network)
            probe.load_state_dict(ema.state)
            log(f"step {step} val IoU (EMA) {json.dumps(evaluate(probe, val, count=32))}")
        if args.time_budget_s and time.monotonic() - t0 >= args.time_budget_s:
            log(f"time budget {args.time_budget_s:.0f} s spent at step {step}")
            break
        if args.time_limit_s and time.monotonic() - t0 > args.time_limit_s and step < args.steps:
            checkpoint()
            log(f"time limit reached at step {step}; resume with --resume")
            return 0
    checkpoint()
    log(f"done: {step} steps in {(time.monotonic() - t0) / 60:.1f} min")
    return finalise(args, caches, weights, val, log)


def set_training(model: torch.nn.Module, freeze: str) -> None:
    """Training mode, with every BatchNorm in eval mode (its statistics fixed) unless ``freeze`` is 'none'."""
    model.train()
    if freeze != "none":
        for m in model.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.eval()


@torch.no_grad()
def recalibrate_bn(model: torch.nn.Module, batches: Iterable[torch.Tensor]) -> None:
    """Re-estimate BatchNorm statistics for (EMA-averaged) weights from ``batches`` of normalised
    inputs: averaged weights and averaged statistics do not match, which costs accuracy until the
    learning rate is tiny."""
    bns = [m for m in model.modules() if isinstance(m, torch.nn.BatchNorm2d)]
    for bn in bns:
        bn.reset_running_stats()
        bn.momentum = None  # cumulative average over the batches below
    model.train()
    for x in batches:
        model(x)
    for bn in bns:
        bn.momentum = 0.1
    model.eval()


def finalise(args: argparse.Namespace, caches: list[data.Cache], weights: list[float], val: data.Cache | None, log) -> int:
    """Pick the final weights from last.pt: the live model, or the EMA with BatchNorm re-estimated,
    whichever has the higher mean validation IoU; write final.pt (and export)."""
    ck = torch.load(args.out / "last.pt", map_location="cpu", weights_only=False)
    live = nets.build(args.network)
    live.load_state_dict(ck["model"])
    ema = nets.build(args.network)
    ema.load_state_dict(ck["ema"])
    if args.freeze == "none":
        # Full-resolution samples from a stream index range no training step used.
        stream = Stream(caches, weights, args.seed + 1, args.full_frac, 10**9)
        recalibrate_bn(ema, (normalise(torch.stack([stream[b * args.batch + i][0] for i in range(args.batch)]).float())
                             for b in range(args.bn_batches)))
        candidates = {"live": live, "ema_bn_recalibrated": ema}
    else:  # the statistics were never trained: the EMA's are the live model's, and re-estimating them would undo that
        candidates = {"live": live, "ema": ema}
    scores = {}
    if val is not None:
        for name, net in candidates.items():
            scores[name] = evaluate(net, val)
            log(f"final val IoU ({name}, {len(val)} scenes) {json.dumps(scores[name])}")
        chosen = max(scores, key=lambda n: (sum(scores[n].values()), n == "live"))
    else:
        chosen = "live"
    save_atomic({"network": args.network, "model": candidates[chosen].state_dict(), "step": ck["step"], "chosen": chosen,
                 "val_iou": scores.get(chosen)}, args.out / "final.pt")
    (args.out / "val_metrics.json").write_text(json.dumps({"chosen": chosen, **scores.get(chosen, {}), "all": scores}, indent=1))
    log(f"final weights: {chosen} -> {args.out / 'final.pt'}")
    if args.export:
        from training import export

        # only a model exported into models/ is the shipped one; a trial export elsewhere must
        # not re-point the runtime's hash at itself
        shipped = args.export.resolve().parent == (REPO / "models").resolve()
        return export.main([str(args.out / "final.pt"), str(args.export)] + (["--record"] if shipped else []))
    return 0

if __name__ == "__main__":
    sys.exit(main())
