"""Adapt a model to a plant from its labelled bundles (`edge finetune`), with the recipe's own loop.

Holds out a share of the bundles (``split``), trains on the rest with
``training.train`` (the project's augmentation, loss, EMA, BatchNorm
re-estimation and final pick, the schedule on a wall-clock budget), exports
one ONNX file, records its SHA-256 beside it and writes a model card with the
before/after figures on the held-out bundles (and on any ``--test`` bundles),
computed by ``edge.segment.eval_cmd.evaluate_bundles``.

The output folder gets ``model.onnx``, ``model.onnx.sha256`` (``sha256sum``
format, what ``[segmenter] model_path`` is checked against), ``card.md`` and
``finetune.json`` (the figures and per-bundle rows). The model file carries
how far the cell carries the spine's ends on (``training.spine_end_choice``,
chosen on the training bundles before the held-out ones are scored).
Checkpoints and the training cache go to ``--work`` (a temporary folder by
default).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shlex
import signal
import sys
import tempfile
import threading
import time
from pathlib import Path

import torch

from edge.files import folder_holding, nearest_existing, write_bytes_atomic
from edge.segment import eval_cmd
from edge.segment.finetune_cmd import DEFAULT_BASE
from edge.segment.evaluate import check_labelled
from edge.segment.infer import default_model_path
from edge.segment.model_file import read_sidecar, sha256_of_file, sidecar_path, write_sidecar
from edge.segment.errors import SegmentError
from edge.segment.shipped import SPINE_SHA256
from edge.segment import spine_ends
from edge.segment import spine_strip as ss
from training import export, nets, spine_end_choice, strip, train
from training.finetune_card import card, tables_of

REPO = train.REPO
HOLD_OUT_SHARE = 0.25
RESERVE_STEPS = 100_000  # --steps upper bound; the wall-clock budget ends the run
MAX_MINUTES = 24 * 60  # a budget is for a shift's break, not an open-ended run
FINETUNED_NETWORK = "sepunet"  # what training.train builds by default, and the cell's Segmenter runs
# The spine pass's strip network is adapted too, from the shipped one, on strips cut around the captures'
# truth spines, half its windows on the band's ends (where P4 and P5 are): the plant's own convention at
# the ends, which the segment pass sees at half the frame's resolution (models/README.md, site section).
STRIP_BASE = REPO / "models" / "spine_strip.pt"
STRIP_STEPS = 2000
STRIP_PER_BUNDLE = 32
STRIP_LR = 1e-3
STRIP_END_SHARE = 0.5
STRIP_FILE = "spine_strip.onnx"
MIN_STAGE_S = 0.1  # the least budget a training stage may get: below it the clock's schedule means nothing
EXPORTS = "export"  # the scratch folder's subfolder for the networks' exports: nothing written into --work itself


def split(bundles: list[Path], share: float = HOLD_OUT_SHARE) -> tuple[list[Path], list[Path]]:
    """(training, held out): sorted by folder name, ``round(share * n)`` (at least 1) held out, evenly spread
    through the order (captures are usually named in time order, so the held-out ones span the session)."""
    ordered = sorted(bundles, key=lambda p: (p.name, str(p)))
    n = len(ordered)
    k = max(1, round(share * n))
    if n - k < 1:
        raise ValueError(f"{n} bundle(s): need at least 2 (one to train on, one held out)")
    held = {int((i + 0.5) * n / k) for i in range(k)}
    return [b for i, b in enumerate(ordered) if i not in held], [b for i, b in enumerate(ordered) if i in held]


def _shown(path: Path) -> str:
    """A path as the card shows it: relative to the checkout when inside it, else absolute."""
    try:
        return str(path.resolve().relative_to(REPO))
    except ValueError:
        return str(path.resolve())


def _check_base(base: Path) -> None:
    """ValueError unless ``base`` holds the weights of a segment network (not the strip network's, not ONNX)."""
    if not base.is_file():
        raise ValueError(f"--base {base}: no such weights file")
    try:
        ckpt = torch.load(base, map_location="cpu", weights_only=False)
    except Exception as exc:  # noqa: BLE001 - a truncated file, an ONNX file, a pickle of something else
        raise ValueError(f"--base {base}: not a checkpoint torch can read ({type(exc).__name__})") from None
    if not isinstance(ckpt, dict) or ckpt.get("network") not in nets.NETWORKS or "model" not in ckpt:
        what = "the spine pass's strip network" if isinstance(ckpt, dict) and "widths" in ckpt else "something else"
        raise ValueError(f"--base {base}: not a segment network's checkpoint ({what}); "
                         f"give e.g. {_shown(DEFAULT_BASE)}")
    if ckpt["network"] != FINETUNED_NETWORK:  # the cell's Segmenter and the fine-tune both take this one
        raise ValueError(f"--base {base}: a {ckpt['network']} network; edge finetune adapts the cell's "
                         f"{FINETUNED_NETWORK} (e.g. {_shown(DEFAULT_BASE)})")
    try:  # a checkpoint of an older or changed network names it and still does not fit it
        nets.build(ckpt["network"]).load_state_dict(ckpt["model"])
    except (RuntimeError, TypeError, AttributeError) as exc:
        first = str(exc).strip().splitlines()[0][:160]
        raise ValueError(f"--base {base}: its weights do not fit the {FINETUNED_NETWORK} network ({first})") from None


def _check_work(work: Path | None, out: Path) -> None:
    """The scratch folder apart from the results', from an earlier run's and from the shipped models: its
    checkpoints and cache are written and may be deleted."""
    if work is None:
        return
    if folder_holding(work, [out]) or folder_holding(out, [work]):
        raise ValueError(f"--work {work} and --out {out} overlap; give them folders apart")
    shipped = default_model_path().parent.resolve()
    if folder_holding(work, [shipped]):
        raise ValueError(f"--work {work} is in the shipped models' folder {shipped}; give a scratch folder elsewhere")
    held = _earlier_results(work)
    if held:
        raise ValueError(f"--work {work} holds {', '.join(held)} of an earlier run; give a scratch folder of its own")
    _check_writable("--work", work)


SHIPPED_LABEL = "the shipped model"


def _base_onnx(base: Path, work: Path, was_shipped: bool = False) -> tuple[str | None, str, bool | None]:
    """The ONNX file that stands for the base weights in the 'before' figures, a label for it and the spine
    pass to score it with (None: as `spine_pass = "auto"` decides). ``was_shipped``: these weights were the
    shipped model when the run was made (a rescore from git), so they are scored as the shipped model was."""
    if base.resolve() == DEFAULT_BASE.resolve():
        return None, f"{SHIPPED_LABEL} ({default_model_path().name})", None  # None: load_default, hash-checked
    net, _ = export.load_checkpoint(base)
    path = work / "base.onnx"
    export.export(net, path)
    if was_shipped:
        return str(path), f"{_shown(base)} (exported; the spine pass on, as when it was {SHIPPED_LABEL})", True
    # not the shipped file, so `spine_pass = "auto"` leaves the pass off for it, as for the adapted model
    return str(path), f"{_shown(base)} (exported; the spine pass off)", None


def _number_refusal(args: argparse.Namespace) -> str | None:
    """Why a number on the command line cannot run (a NaN budget never ends), or None."""
    if not (math.isfinite(args.minutes) and 0 < args.minutes <= MAX_MINUTES):
        return f"--minutes must be a positive number up to {MAX_MINUTES}, got {args.minutes}"
    if not (math.isfinite(args.strip_share) and 0 <= args.strip_share < 1):
        return f"--strip-share must be in [0, 1), got {args.strip_share}"
    stages = {"the segment network": 1 - args.strip_share, "the strip network": args.strip_share}
    for stage, share in stages.items():  # a budget of 0 s reads as "no budget" to the training loop
        if share > 0 and args.minutes * 60 * share < MIN_STAGE_S:
            return (f"--minutes {args.minutes:g} with --strip-share {args.strip_share:g} gives {stage} under "
                    f"{MIN_STAGE_S:g} s; give more minutes")
    if not (math.isfinite(args.lr) and args.lr > 0):
        return f"--lr must be a positive number, got {args.lr}"
    if not (math.isfinite(args.ema) and 0 <= args.ema < 1):
        return f"--ema must be in [0, 1), got {args.ema}"
    for name in ("threads", "batch", "bn_batches"):
        if getattr(args, name) < 1:
            return f"--{name.replace('_', '-')} must be at least 1, got {getattr(args, name)}"
    if args.warmup < 0:
        return f"--warmup must be >= 0, got {args.warmup}"
    if not 0 <= args.seed < 2 ** 63:  # numpy takes no negative seed, torch none past 63 bits
        return f"--seed must be in [0, 2**63), got {args.seed}"
    if args.spine_end_mm is not None:
        try:
            spine_ends.check_mm(args.spine_end_mm, "--spine-end-mm")
        except ValueError as exc:
            return str(exc)
    if args.work is not None and args.work.exists() and not args.work.is_dir():
        return f"--work {args.work} is a file; name a folder"
    return None


def run(args: argparse.Namespace) -> int:
    t_start = time.monotonic()
    bad = _number_refusal(args)
    if bad:
        print(f"edge finetune: {bad}", file=sys.stderr)
        return 2
    bundles = [Path(b) for b in args.bundles]
    tests = [Path(b) for b in args.test]
    try:
        if len({b.resolve() for b in bundles} | {t.resolve() for t in tests}) != len(bundles) + len(tests):
            raise ValueError("a bundle is given twice (or is both a training and a --test bundle)")
        train_set, held = split(bundles)
        check_labelled(bundles + tests)  # BundleError names the file
        _check_base(args.base)
        _check_out(args.out)
        _check_work(args.work, args.out)
        for flag, folder in (("--out", args.out), ("--work", args.work)):
            bundle = folder_holding(folder, bundles + tests) if folder is not None else None
            if bundle is not None:
                raise ValueError(f"{flag} {folder} is inside the bundle {bundle}: its files would become part of "
                                 "that bundle; name a folder elsewhere")
    except Exception as exc:  # noqa: BLE001 - any bad input is a usage error with its message
        print(f"edge finetune: {exc}", file=sys.stderr)
        return 2
    print(f"training on {len(train_set)} bundles, holding out {len(held)}: {', '.join(b.name for b in held)}", flush=True)
    tmp = None
    if args.work is None:
        tmp = tempfile.TemporaryDirectory(prefix="edge-finetune-")
        work = Path(tmp.name)
    else:
        work = args.work
        work.mkdir(parents=True, exist_ok=True)
    # a stop (kill, timeout, systemd) ends the run as Ctrl-C does: the temporary folder's cache and checkpoints
    # go too (a handler can be set from the main thread only; a caller's thread keeps its own)
    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _stop) if main_thread else None
    try:
        return _finetune(args, train_set, held, tests, work, t_start)
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, previous)
        if tmp is not None:
            tmp.cleanup()


def _stop(signum, frame) -> None:
    raise SystemExit(128 + signum)


OUT_FILES = ("model.onnx", "model.onnx.sha256", STRIP_FILE, STRIP_FILE + ".sha256", "card.md", "finetune.json")


def _check_out(out: Path) -> None:
    """--out must take the results when the minutes are spent, and must not hold an earlier run's."""
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} is a file; name a folder")
    held = _earlier_results(out)
    if held:
        raise ValueError(f"--out {out} already holds {', '.join(held)} of an earlier run; name a new folder "
                         "(or move that one away)")
    _check_writable("--out", out)


def _earlier_results(folder: Path) -> list[str]:
    """The files of a fine-tune's results already in ``folder``."""
    return [n for n in OUT_FILES if (folder / n).exists()]


def _check_writable(flag: str, folder: Path) -> None:
    """ValueError unless ``folder`` is, or can be made in, a writable folder."""
    nearest = nearest_existing(folder)
    if not nearest.is_dir() or not os.access(nearest, os.W_OK):
        raise ValueError(f"{flag} {folder} cannot be written ({nearest} is "
                         f"{'not a folder' if not nearest.is_dir() else 'read-only'})")


def _evaluate(model: str | None, groups: dict[str, list[Path]], threads: int,
              spine_pass: bool | tuple[str, str] | None = None) -> dict[str, tuple[list, dict]]:
    out = {}
    for name, folders in groups.items():
        if folders:
            opts = {} if spine_pass is None else {"spine_pass": spine_pass}
            out[name] = eval_cmd.evaluate_bundles(model, folders, threads=threads, **opts)
    return out


def _adapt_strip(args: argparse.Namespace, train_set: list[Path], work: Path, exports: Path) -> dict | None:
    """The strip network adapted to the training bundles, its log in ``work``, exported to ``exports``; what the card records
    (None: the bundles have no spine to adapt it to)."""
    t0 = time.monotonic()
    log = train.start_run(argparse.Namespace(out=work / "strip", seed=args.seed, threads=args.threads,
                                             stage="the spine pass's strip network", base=str(STRIP_BASE)))
    net = strip.initial_net(STRIP_BASE)
    strips = strip.bundle_strips(train_set, STRIP_PER_BUNDLE, args.seed)
    if not strips:  # no training bundle's truth has a spine band to cut strips around
        print("no strips: the training bundles' truth has no spine band; the strip network is not adapted", flush=True)
        return None
    budget_s = args.minutes * 60 * args.strip_share
    opts = strip.FitOptions(STRIP_STEPS, lr=STRIP_LR, seed=args.seed, end_share=STRIP_END_SHARE, time_budget_s=budget_s)
    before = strip.spine_iou(net, strips[::4])
    model, steps = strip.fit(net, strips, opts, log)
    after = strip.spine_iou(model, strips[::4])
    export.export(model, exports / STRIP_FILE, height=ss.STRIP_HEIGHT_PX, width=512)
    return {"file": STRIP_FILE, "base": _shown(STRIP_BASE), "base_sha256": sha256_of_file(STRIP_BASE),
            "strips": len(strips), "steps": steps, "batch": opts.batch, "budget_s": round(budget_s, 1),
            "train_s": round(time.monotonic() - t0, 1), "lr": STRIP_LR, "end_share": STRIP_END_SHARE,
            "iou_training_strips": [round(before, 4), round(after, 4)]}


def _spine_ends(args: argparse.Namespace, model: Path, spine: tuple[str, None] | None, train_set: list[Path]) -> dict:
    """How far the cell is to carry the spine's ends on with this model: --spine-end-mm, else chosen on the
    training bundles; written into the model file (nothing for 0). What the card records."""
    if args.spine_end_mm is not None:
        ends = {"mm": args.spine_end_mm, "chosen": "given"}
    else:
        t0 = time.monotonic()
        ends = {**spine_end_choice.choose(model, spine, train_set, args.threads), "chosen": "training bundles"}
        ends["choice_s"] = round(time.monotonic() - t0, 1)
        print("spine ends, on the training bundles: " + ", ".join(
            f"{r['mm']:g} mm {r['plans']} plans {r['curves']} curves" for r in ends["grid"])
            + f"; chosen {ends['mm']:g} mm", flush=True)
    if ends["mm"] > 0:  # repr: the file and the record hold the same number
        export.set_metadata(model, spine_ends.METADATA_KEY, repr(float(ends["mm"])))
    return ends


def _finetune(args: argparse.Namespace, train_set: list[Path], held: list[Path], tests: list[Path], work: Path, t_start: float) -> int:
    groups = {"held_out": held, "test": tests}
    exports = work / EXPORTS
    exports.mkdir(parents=True, exist_ok=True)
    base_model, base_label, base_spine_pass = _base_onnx(args.base, exports)
    before = _evaluate(base_model, groups, args.threads, base_spine_pass)
    targv = ["--out", str(work / "run"), "--cache-root", str(work / "cache"), "--no-synth",
             "--bundles", *map(str, train_set), "--init", str(args.base),
             "--steps", str(RESERVE_STEPS), "--time-budget-s", str(args.minutes * 60 * (1 - args.strip_share)),
             "--batch", str(args.batch),
             "--lr", str(args.lr), "--warmup", str(args.warmup), "--ema", str(args.ema), "--low-res-frac", "0",
             "--seed", str(args.seed), "--threads", str(args.threads), "--val-every", str(RESERVE_STEPS),
             "--bn-batches", str(args.bn_batches), "--loss", args.loss, "--freeze", args.freeze,
             "--export", str(exports / "model.onnx")]
    t_train = time.monotonic()
    rc = train.run(train.parse(targv))
    train_s = time.monotonic() - t_train
    if rc != 0:
        keep = "" if args.work else " (give --work DIR to keep it)"
        print(f"edge finetune: training failed (exit {rc}); its log: {work / 'run' / 'train.log'}{keep}", file=sys.stderr)
        return 1
    final = torch.load(work / "run" / "final.pt", map_location="cpu", weights_only=False)
    strip_facts = _adapt_strip(args, train_set, work, exports) if args.strip_share > 0 else None
    ends = _spine_ends(args, exports / "model.onnx", (str(exports / STRIP_FILE), None) if strip_facts else None, train_set)
    model = args.out / "model.onnx"
    args.out.mkdir(parents=True, exist_ok=True)
    write_bytes_atomic(model, (exports / "model.onnx").read_bytes())  # no hash file yet: the cell would refuse it
    digest = sha256_of_file(model)
    spine = None
    if strip_facts:
        spine_file = args.out / STRIP_FILE
        write_bytes_atomic(spine_file, (exports / STRIP_FILE).read_bytes())
        strip_facts["sha256"] = write_sidecar(spine_file)
        spine = (str(spine_file), strip_facts["sha256"])
    after = _evaluate(str(model), groups, args.threads, spine)

    facts = {
        "command": "edge finetune " + " ".join(shlex.quote(a) for a in sys.argv[2:]) if len(sys.argv) > 2 else "",
        "trained_on": [str(b) for b in train_set], "held_out": [str(b) for b in held], "test": [str(b) for b in tests],
        "base": {"file": _shown(args.base), "sha256": sha256_of_file(args.base), "before_model": base_label},
        "model": {"file": model.name, "sha256": digest},
        "minutes_budget": args.minutes, "strip_share": args.strip_share,
        "train_s": round(train_s, 1), "total_s": round(time.monotonic() - t_start, 1),
        "steps": int(final["step"]), "samples": int(final["step"]) * args.batch, "final_pick": final.get("chosen"),
        "lr": args.lr, "batch": args.batch, "warmup": args.warmup, "ema": args.ema, "seed": args.seed, "loss": args.loss,
        "freeze": args.freeze,
        "note": args.note, "load_average": round(os.getloadavg()[0], 1), "spine_model": strip_facts,
        "spine_ends": ends,
    }
    _write_results(args.out, facts, before, after)
    # last: the cell refuses a model without its hash file, so an interrupted run leaves none it would take
    if write_sidecar(model) != digest:
        raise RuntimeError(f"{model} changed while it was written")
    print(f"\nwrote {model} (sha256 {digest}), {model}.sha256, card.md; "
          f"{facts['steps']} steps in {train_s / 60:.1f} min, {facts['total_s'] / 60:.1f} min in all", flush=True)
    return 0


def _write_results(out: Path, facts: dict, before: dict, after: dict) -> None:
    """Print the before/after tables; write finetune.json and card.md."""
    facts = {**facts, "scored": f"{time.strftime('%Y-%m-%d', time.gmtime())}, {_standard()}",
             "before": {g: {"summary": s, "rows": r} for g, (r, s) in before.items()},
             "after": {g: {"summary": s, "rows": r} for g, (r, s) in after.items()}}
    sections, tables = tables_of(facts)
    for g, text in tables.items():
        print(f"\n{sections[g]}\n{text}", flush=True)
    text = card(facts, sections, tables)  # first: a record it cannot render leaves both files as they were
    write_bytes_atomic(out / "finetune.json", json.dumps(facts, indent=1, default=float).encode())
    write_bytes_atomic(out / "card.md", text.encode())


def _standard() -> str:
    """Which cutting standard the planner of this checkout follows (the spec's title line)."""
    spec = REPO / "docs" / "spec" / "CUTTING.md"
    try:
        title = spec.read_text(encoding="utf-8").splitlines()[0].lstrip("# ").strip()
    except (OSError, IndexError):
        return "the planner of this checkout"
    return f"the planner of this checkout ({title})"


def _before_strip(facts: dict) -> tuple[bool, str | None]:
    """Whether the record's 'before' figures were scored with the spine pass (not before there was one), and
    the SHA-256 of its strip network where the record says (records since the hash was recorded)."""
    for group in (facts.get("before") or {}).values():
        summary = group["summary"]
        if summary.get("spine_pass"):
            return True, (summary.get("spine_model") or {}).get("sha256")
    return False, None


def _is_recorded(path: Path, sha256: str) -> bool:
    """The file is there and is the one the run's record names."""
    return path.is_file() and sha256_of_file(path) == sha256


def rescore(out: Path, threads: int = 2, base_file: Path | None = None) -> int:
    """Score a finished fine-tune again (the same bundles, the base and the model; e.g. after a planner change)
    and rewrite its tables, finetune.json and card.md. Run from where the fine-tune ran (its paths are as given).
    The base must be the weights the run started from (their SHA-256 as recorded): ``base_file`` when they
    are no longer at the recorded path (the shipped weights move on), e.g. taken from git."""
    try:
        facts = json.loads((out / "finetune.json").read_text())
        model, recorded = out / facts["model"]["file"], Path(facts["base"]["file"])
        model_sha, base_sha = str(facts["model"]["sha256"]), str(facts["base"]["sha256"])
        groups = {g: [Path(b) for b in facts[g]] for g in ("held_out", "test")}
        strip_rec = facts.get("spine_model")  # the run's strip network, if it adapted one
        spine = (out / strip_rec["file"], str(strip_rec["sha256"])) if strip_rec else None
        before_strip = _before_strip(facts)
        for key in ("before", "after"):
            facts.pop(key, None)
        card(facts, {}, {})  # every field the card needs, before any scoring
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:  # ValueError: JSONDecodeError too
        print(f"{out / 'finetune.json'}: not a fine-tune's record ({type(exc).__name__}: {exc})", file=sys.stderr)
        return 2
    checks = [(model, model_sha, "model")] + ([(spine[0], spine[1], "strip network")] if spine else [])
    for path, sha, what in checks:
        if not _is_recorded(path, sha):  # before any scoring
            print(f"{path} is not the {what} finetune.json records", file=sys.stderr)
            return 2
        try:
            beside = read_sidecar(path)
        except SegmentError:  # none, or not a hash
            beside = None
        if beside != sha:  # the cell would refuse the folder: no card says otherwise
            print(f"{sidecar_path(path)} does not hold the {what}'s SHA-256 (an interrupted run?): the cell "
                  "refuses the folder as it is", file=sys.stderr)
            return 2
    before_on, before_sha = before_strip
    if before_on and before_sha not in (None, SPINE_SHA256):
        print(f"the 'before' figures were scored with the strip network {before_sha[:12]}..., and this checkout "
              f"ships {SPINE_SHA256[:12]}...: they would be another model's; re-score from a checkout of then",
              file=sys.stderr)
        return 2
    base = base_file or (recorded if recorded.is_absolute() else REPO / recorded)  # as _shown wrote it
    if not _is_recorded(base, base_sha):
        print(f"{base} is not the base finetune.json records (SHA-256 {base_sha[:12]}...): the "
              "'before' column would be another model's; give those weights with --base FILE", file=sys.stderr)
        return 2
    try:
        check_labelled([b for g in groups.values() for b in g])
    except ValueError as exc:  # BundleError is one: a bundle moved or damaged since the run
        print(f"{out / 'finetune.json'}: its bundles cannot be scored: {exc}", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="edge-rescore-") as tmp:
        was_shipped = facts["base"].get("scored_as_shipped", facts["base"].get("before_model", "").startswith(SHIPPED_LABEL))
        base_model, facts["base"]["before_model"], spine_pass = _base_onnx(base, Path(tmp), was_shipped)
        facts["base"]["scored_as_shipped"] = was_shipped  # kept: the label changes, a second rescore must not
        if not before_on:  # scored without the spine pass (a base shipped before there was one): so again
            spine_pass = False
            facts["base"]["before_model"] = facts["base"]["before_model"].replace("the spine pass on", "the spine pass off")
        elif before_sha is None:
            facts["base"]["before_model"] += "; the record does not name its strip network: this checkout's"
        before = _evaluate(base_model, groups, threads, spine_pass)
    _write_results(out, facts, before, _evaluate(str(model), groups, threads, spine))
    return 0


if __name__ == "__main__":  # python -m training.finetune --rescore DIR
    p = argparse.ArgumentParser(description="re-score a fine-tuned model (edge finetune's output folder)")
    p.add_argument("--rescore", type=Path, required=True, metavar="DIR")
    p.add_argument("--base", type=Path, help="the base weights the run started from (default: its recorded path)")
    a = p.parse_args()
    sys.exit(rescore(a.rescore, base_file=a.base))
