"""Train the spine pass's strip network (edge.segment.spine_pass) on the CPU.

    python -m training.strip --out data/run_strip [--scenes 1200] [--steps 8000] [--end-share 0.5] \
        [--init models/spine_strip.pt] [--export models/spine_strip.onnx]
                                                (make train-spine: the shipped run, --end-share 0, no --init)

Strips are cut from the project's synthetic scenes (training seeds, never the
samples or site captures) around their **truth** spine, with the segment
pass's errors simulated so that the network learns to correct them, not to
trust them: the band's ends trimmed by up to a fifth of its length (a band
ended early), the strip run on past them by up to twice the runtime's reach
(more of the rump and neck beyond a band's end), a share of its pixels dropped, the strip's scale off by up to
10 %, and in training the centre line shifted across by up to 12 strip px.
The network is a SepUNet of its own widths with two classes (not spine,
spine); loss cross-entropy + soft Dice on the spine; AdamW, warm-up + cosine,
EMA with BatchNorm re-estimated; validation IoU of the spine inside the strip
on validation seeds. ``--end-share``: that share of the training windows is
placed on one of the band's ends, where the key points P4 and P5 lie (the
model card's "Levers measured and not kept" has what it gave). The strips are cached as one .npz per seed range under
``data/strip_cache/``.
"""

from __future__ import annotations

import argparse
import math
import shutil
import sys
import time
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path

import cv2
import numpy as np
import torch
from torch.nn import functional as F

from edge.segment import preprocess as pp
from edge.segment import spine_strip as ss
from edge.segment.seeds import VAL_SEEDS, outside_training
from training import augment, nets
from training.export import REPO, check, export, load_checkpoint, normalise, record
from training.train import EMA, recalibrate_bn, start_run

WIDTHS = (16, 24, 48, 64)
STRIPS_PER_SCENE = 2
MAX_TRIM_FRAC = 0.2  # of the band's length, at each end
MAX_SHIFT_PX = 12  # the centre line's error across the band, strip px
CUT_VERSION = 2  # in the cache's name: bumped whenever cut_strips changes
END_MARGIN_PX = 16  # an end-placed window holds the band's end at least this far inside it


def cut_strips(color: np.ndarray, spine: np.ndarray, body: np.ndarray, rng: np.random.Generator,
               count: int = STRIPS_PER_SCENE) -> list[tuple[np.ndarray, np.ndarray]]:
    """(colour strip, spine label 0/1) pairs around a scene's truth spine, the segment pass's errors simulated."""
    ys, xs = np.nonzero(spine)
    bys, bxs = np.nonzero(body)
    if xs.size < ss.MIN_SPINE_PIXELS or bxs.size == 0:
        return []
    box = pp.crop_box(bxs.min(), bys.min(), bxs.max() - bxs.min() + 1, bys.max() - bys.min() + 1)
    whole = ss.fit_strip(xs, ys, 1.0)
    (ox, oy), (ax, ay) = whole.origin, whole.along
    s = (xs - ox) * ax + (ys - oy) * ay
    lo, hi = float(s.min()), float(s.max())
    out = []
    for _ in range(count):
        step = box.w / (ss.STRIP_SCALE * pp.SEGMENT_SIZE[0]) * rng.uniform(0.9, 1.1)
        trim = rng.uniform(-0.2, 1.0, 2).clip(0, None) * rng.uniform(0, MAX_TRIM_FRAC, 2)  # often none
        keep = (s >= lo + trim[0] * (hi - lo)) & (s <= hi - trim[1] * (hi - lo))
        keep &= rng.random(s.size) < rng.uniform(0.3, 1.0)
        # run on further past the ends than the runtime does, so more of what lies beyond a band's end is seen
        strip = ss.fit_strip(xs[keep], ys[keep], step, reach_frac=rng.uniform(ss.END_REACH_FRAC, 2 * ss.END_REACH_FRAC))
        if strip is None:
            continue
        map_x, map_y = ss.frame_maps(strip)
        img = cv2.remap(color, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        lab = cv2.remap(spine.astype(np.float32), map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT) > 0.5
        out.append((img, lab.astype(np.uint8)))
    return out


def _scene_strips(seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    from edge.synth import generate_scene

    b = generate_scene(seed, with_depth=False)
    return cut_strips(b.color_bgr, b.truth["spine"], b.truth["body"], np.random.default_rng([seed, 0x5714]))


def strip_cache(root: Path, first_seed: int, count: int, workers: int, log) -> list[tuple[np.ndarray, np.ndarray]]:
    """The strips of ``count`` scenes from ``first_seed``, rendered once into ``root``."""
    from edge.synth import GENERATOR_VERSION

    path = root / f"strips{CUT_VERSION}_{GENERATOR_VERSION.split()[-1]}_{first_seed}_{count}.npz"
    if not path.exists():
        t0 = time.time()
        with get_context("fork").Pool(workers) as pool:
            per_scene = pool.map(_scene_strips, range(first_seed, first_seed + count), chunksize=8)
        pairs = [p for scene in per_scene for p in scene]
        root.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp.npz")
        np.savez(tmp, **{f"i{k}": im for k, (im, _) in enumerate(pairs)}, **{f"l{k}": lb for k, (_, lb) in enumerate(pairs)})
        tmp.rename(path)
        log(f"cache {path.name}: {len(pairs)} strips of {count} scenes in {time.time() - t0:.0f} s")
    z = np.load(path)
    return [(z[f"i{k}"], z[f"l{k}"]) for k in range(len(z.files) // 2)]


def _band_ends(lab: np.ndarray) -> tuple[int, int] | None:
    """The first and last strip column with spine in the label, None without any."""
    cols = np.nonzero((lab == 1).any(axis=0))[0]
    return (int(cols[0]), int(cols[-1])) if cols.size else None


def _window(rng: np.random.Generator, img: np.ndarray, lab: np.ndarray, width: int,
            at_end: bool = False, randconv: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """A training window of ``width`` along the strip, shifted across, mirrored, recoloured.
    ``at_end``: placed so that one of the band's ends lies in it, at least END_MARGIN_PX inside.
    ``randconv``: recoloured by a random convolution as well (augment.random_convolution)."""
    h, w = lab.shape
    ends = _band_ends(lab) if at_end and w > width else None
    if ends is not None:
        end = ends[int(rng.integers(2))]
        x = int(np.clip(end - rng.integers(END_MARGIN_PX, width - END_MARGIN_PX), 0, w - width))
        img, lab = img[:, x : x + width], lab[:, x : x + width]
    elif w > width:
        x = int(rng.integers(0, w - width + 1))
        img, lab = img[:, x : x + width], lab[:, x : x + width]
    else:
        img = cv2.copyMakeBorder(img, 0, 0, 0, width - w, cv2.BORDER_REPLICATE)
        lab = np.pad(lab, ((0, 0), (0, width - w)), constant_values=augment.IGNORE)
    dy = int(rng.integers(-MAX_SHIFT_PX, MAX_SHIFT_PX + 1))
    if dy:
        m = np.float32([[1, 0, 0], [0, 1, dy]])
        img = cv2.warpAffine(img, m, (width, h), borderMode=cv2.BORDER_REPLICATE)
        lab = cv2.warpAffine(lab, m, (width, h), flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT,
                             borderValue=augment.IGNORE)
    if rng.random() < 0.5:
        img, lab = img[:, ::-1], lab[:, ::-1]
    if rng.random() < 0.5:
        img, lab = img[::-1], lab[::-1]
    img, lab = augment.photometric(rng, np.ascontiguousarray(img), np.ascontiguousarray(lab))
    return (augment.random_convolution(rng, img) if randconv else img), lab


def _batch(rng, strips, n: int, width: int, end_share: float = 0.0,
           randconv_share: float = 0.0) -> tuple[torch.Tensor, torch.Tensor]:
    """``n`` windows of random strips; ``end_share`` of them (on average) hold one of the band's ends,
    ``randconv_share`` are put through a random convolution."""
    pairs = []
    for _ in range(n):
        img, lab = strips[int(rng.integers(len(strips)))]
        at_end = bool(end_share) and rng.random() < end_share  # no draw at 0: the recipe's windows as before
        randconv = bool(randconv_share) and rng.random() < randconv_share  # likewise
        pairs.append(_window(rng, img, lab, width, at_end, randconv))
    x = torch.from_numpy(np.stack([im.transpose(2, 0, 1) for im, _ in pairs]).astype(np.float32))
    return normalise(x), torch.from_numpy(np.stack([lb for _, lb in pairs]).astype(np.int64))


def loss_of(logits: torch.Tensor, lab: torch.Tensor) -> torch.Tensor:
    """Cross-entropy + soft Dice of the spine, on the logits resized to the labels."""
    logits = F.interpolate(logits, size=lab.shape[-2:], mode="bilinear", align_corners=False)
    ce = F.cross_entropy(logits, lab, ignore_index=augment.IGNORE)
    valid = (lab != augment.IGNORE).float()
    prob = torch.softmax(logits, 1)[:, 1] * valid
    truth = (lab == 1).float() * valid
    dice = 1 - (2 * (prob * truth).sum((1, 2)) + 1) / (prob.sum((1, 2)) + truth.sum((1, 2)) + 1)
    return ce + dice.mean()


def spine_iou(model: torch.nn.Module, strips) -> float:
    """Pooled IoU of the spine over whole strips (padded to the network's multiple)."""
    model.eval()
    inter = union = 0
    with torch.no_grad():
        for img, lab in strips:
            w = img.shape[1]
            pad = -(-w // ss.STRIP_MULTIPLE_PX) * ss.STRIP_MULTIPLE_PX
            x = cv2.copyMakeBorder(img, 0, 0, 0, pad - w, cv2.BORDER_REPLICATE)
            t = normalise(torch.from_numpy(x.transpose(2, 0, 1)[None].astype(np.float32)))
            lg = F.interpolate(model(t), size=x.shape[:2], mode="bilinear", align_corners=False)[0, :, :, :w]
            pred, truth = (lg[1] > lg[0]).numpy(), lab == 1
            inter += int((pred & truth).sum())
            union += int((pred | truth).sum())
    return inter / max(union, 1)


def initial_net(init: Path | None) -> torch.nn.Module:
    """The strip network to train: fresh, or the weights of ``init`` (a checkpoint of this recipe)."""
    if init is None:
        return nets.SepUNet(widths=WIDTHS, num_classes=2)
    try:
        net, ckpt = load_checkpoint(init)
    except (KeyError, RuntimeError) as exc:  # weights that do not fit the network their checkpoint names
        raise SystemExit(f"--init {init}: not a strip network of this recipe ({exc})") from None
    if tuple(ckpt.get("widths", ())) != WIDTHS:
        raise SystemExit(f"--init {init}: widths {ckpt.get('widths')}, this recipe's are {WIDTHS}")
    return net


def _ema_model(ema: EMA, rng, strips, args) -> torch.nn.Module:
    """The EMA weights with BatchNorm statistics re-estimated on 20 training batches."""
    m = nets.SepUNet(widths=WIDTHS, num_classes=2)
    m.load_state_dict(ema.state)
    recalibrate_bn(m, (_batch(rng, strips, args.batch, args.window)[0] for _ in range(20)))
    return m


@dataclass(frozen=True)
class FitOptions:
    steps: int
    batch: int = 8
    window: int = 256
    lr: float = 2e-3
    seed: int = 5
    end_share: float = 0.0
    randconv_share: float = 0.0
    time_budget_s: float = 0.0  # > 0: the cosine follows the clock and the run ends when it is spent


def fit(net: torch.nn.Module, strips, opt: FitOptions, log, val=None,
        best_to: Path | None = None) -> tuple[torch.nn.Module, int]:
    """Train ``net`` on ``strips``: AdamW, 50 warm-up steps, cosine; the EMA weights (BatchNorm re-estimated)
    and the steps run. With ``val``: every 1 000 steps and at the end the EMA is scored there and the best
    saved to ``best_to``; without: the last EMA is the result."""

    def save(model: torch.nn.Module, step: int, iou: float) -> None:
        torch.save({"widths": WIDTHS, "model": model.state_dict(), "step": step, "val_iou": iou}, best_to)

    rng = np.random.default_rng(opt.seed)
    adam = torch.optim.AdamW(net.parameters(), lr=opt.lr, weight_decay=1e-4)
    ema = EMA(net, 0.995)
    best, t0, model, step = -1.0, time.monotonic(), None, 0
    for step in range(1, opt.steps + 1):
        frac = step / opt.steps
        if opt.time_budget_s:
            frac = max(frac, (time.monotonic() - t0) / opt.time_budget_s)
        lr = opt.lr * min(1.0, step / 50) * 0.5 * (1 + math.cos(math.pi * min(1.0, frac)))
        for g in adam.param_groups:
            g["lr"] = lr
        net.train()
        x, y = _batch(rng, strips, opt.batch, opt.window, opt.end_share, opt.randconv_share)
        loss = loss_of(net(x), y)
        adam.zero_grad()
        loss.backward()
        adam.step()
        ema.update(net)
        last = step == opt.steps or frac >= 1.0
        if step % 100 == 0:
            log(f"step {step}/{opt.steps} loss {loss.item():.4f} lr {lr:.2e} {time.monotonic() - t0:.0f} s")
        if val is not None and (step % 1000 == 0 or last):
            model = _ema_model(ema, rng, strips, opt)
            iou = spine_iou(model, val)
            log(f"step {step}: validation spine IoU in the strip {iou:.4f} (EMA)")
            if iou > best:
                best = iou
                if best_to is not None:
                    save(model, step, iou)
        if last:
            break
    if val is None:
        model = _ema_model(ema, rng, strips, opt)
    log(f"{step} steps in {time.monotonic() - t0:.0f} s")
    return model, step


def bundle_strips(bundles, per_bundle: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """The strips of labelled bundles (truth/ masks; a plant's captures for edge finetune), as ``cut_strips``
    cuts a scene's: ``per_bundle`` each, with the segment pass's errors simulated."""
    from edge.bundle import read_bundle

    out = []
    for i, folder in enumerate(bundles):
        b = read_bundle(folder)
        out += cut_strips(b.color_bgr, b.truth["spine"], b.truth["body"], np.random.default_rng([seed, i, 0x5714]),
                          count=per_bundle)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--cache-root", type=Path, default=Path("data/strip_cache"))
    p.add_argument("--scenes", type=int, default=1200)
    p.add_argument("--scene-seed", type=int, default=1_109_000)
    p.add_argument("--val-scenes", type=int, default=40)
    p.add_argument("--steps", type=int, default=8000)
    p.add_argument("--batch", type=int, default=8)
    p.add_argument("--window", type=int, default=256, help="strip px along the band per training sample")
    p.add_argument("--end-share", type=float, default=0.0,
                   help="share of training windows placed on one of the band's ends (0: anywhere along the strip)")
    p.add_argument("--randconv-share", type=float, default=0.0,
                   help="share of training windows recoloured by a random convolution (0: none)")
    p.add_argument("--init", type=Path, help="start from these weights (a strip run's final.pt, models/spine_strip.pt)")
    p.add_argument("--lr", type=float, default=2e-3)
    p.add_argument("--seed", type=int, default=5)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--workers", type=int, default=2, help="processes rendering the scenes")
    p.add_argument("--export", type=Path, help="write the ONNX model here")
    args = p.parse_args(argv)
    for name in ("end_share", "randconv_share"):
        if not 0.0 <= getattr(args, name) <= 1.0:
            p.error(f"--{name.replace('_', '-')}: a share from 0 to 1, got {getattr(args, name)}")
    outside = outside_training(args.scene_seed, args.scenes)
    if outside:
        p.error(f"--scene-seed: {outside}")
    log = start_run(args)  # seeds torch: the fresh network's weights come after it
    net = initial_net(args.init)  # before the strips render: a wrong --init fails at once
    strips = strip_cache(args.cache_root, args.scene_seed, args.scenes, args.workers, log)
    val = strip_cache(args.cache_root, VAL_SEEDS.start + 500, args.val_scenes, args.workers, log)
    log(f"{len(strips)} training strips, {len(val)} validation; {nets.count_parameters(net)} parameters")
    fit(net, strips, FitOptions(args.steps, args.batch, args.window, args.lr, args.seed, args.end_share,
                                args.randconv_share), log, val=val, best_to=args.out / "final.pt")
    if args.export:
        model, ckpt = load_checkpoint(args.out / "final.pt")
        export(model, args.export, height=ss.STRIP_HEIGHT_PX, width=512)
        diff = check(model, args.export)
        log(f"exported {args.export} (step {ckpt['step']}, validation IoU {ckpt['val_iou']:.4f}), "
            f"max |onnx - torch| {diff:.2e}")
        if diff > 1e-3:
            return 1
        if args.export.resolve().parent == (REPO / "models").resolve():  # the shipped one: its hash recorded
            log(f"sha256 {record(args.export, 'SPINE')} recorded in edge/segment/shipped.py")
            shutil.copyfile(args.out / "final.pt", args.export.with_suffix(".pt"))  # re-exportable later
    return 0


if __name__ == "__main__":
    sys.exit(main())
