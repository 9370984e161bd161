"""`edge synth --out DIR --count N --seed S [--size WxH] [--raw-frames]`.

Writes synthetic frame bundles DIR/scene_00000, scene_00001, ... from seeds
S, S+1, ... (each bundle's meta.json records its seed, from which the scene
is drawn again exactly, and the main drawn parameters: breed, layout, flips,
look, damage). Exit status 0 on success, 2 for a bad command line, an output
folder that already holds one of the bundles or one that cannot be written.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from edge.argtypes import SEED, int_in
from edge.bundle import COLOUR_MODES_TEXT, MAX_RAW_FRAMES, is_colour_mode, write_bundle
from edge.files import output_file_refusal
from edge.synth.scene import generate_scene

EXIT_OK, EXIT_USAGE = 0, 2
MAX_SCENES = 99_999  # scene_NNNNN: five digits


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"size must be WxH, e.g. 1280x720, got {text!r}") from None
    if not is_colour_mode(w, h):
        raise argparse.ArgumentTypeError(f"size {w}x{h} is not one of the Kinect's colour modes {COLOUR_MODES_TEXT}")
    return w, h


def _out_refusal(out: Path) -> str | None:
    """Why --out cannot take bundles, found before the first scene is drawn; None when it can."""
    if out.exists() and not out.is_dir():
        return f"--out {out} is a file; name a folder"
    return output_file_refusal(out / "scene_00000", "--out")


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, type=Path, help="folder to write scene_NNNNN bundles into")
    parser.add_argument("--count", type=int_in(1, MAX_SCENES), default=1,
                        help=f"number of scenes (default 1, at most {MAX_SCENES})")
    parser.add_argument("--seed", type=SEED, default=0, help="seed of the first scene (default 0)")
    parser.add_argument("--size", type=_size, default=(1280, 720), help="colour mode WxH (default 1280x720)")
    parser.add_argument("--raw-frames", action="store_true", help="also write the raw depth frames depth_NN.png")
    parser.add_argument("--frames", type=int, default=10, help="depth frames averaged per scene (default 10)")


def run(args: argparse.Namespace) -> int:
    out: Path = args.out
    if not 1 <= args.frames <= MAX_RAW_FRAMES:
        print(f"edge synth: --frames must be 1..{MAX_RAW_FRAMES}, got {args.frames}", file=sys.stderr)
        return EXIT_USAGE
    targets = [out / f"scene_{i:05d}" for i in range(args.count)]
    try:
        clash = [t for t in targets if t.exists()]  # first: a second run into the same --out is the likely mistake
        refusal = f"{clash[0]} already exists; choose another --out" if clash else _out_refusal(out)
    except OSError as exc:  # a folder this user cannot search
        refusal = f"--out {out}: {exc.strerror}"
    if refusal:
        print(f"edge synth: {refusal}", file=sys.stderr)
        return EXIT_USAGE
    t0 = time.perf_counter()
    for i, target in enumerate(targets):
        b = generate_scene(args.seed + i, size=args.size, with_depth=True, raw_frames=args.raw_frames,
                           n_frames=args.frames)
        try:
            write_bundle(b, target)
        except OSError as exc:  # a full disk: the bundles written so far stay whole, this one is not left half
            print(f"edge synth: cannot write {target}: {exc.strerror or exc}; {i} of {args.count} written",
                  file=sys.stderr)
            return EXIT_USAGE
        m = b.meta
        print(f"{target}  seed={m['seed']} breed={m['breed']} flips=v{int(m['flip_vertical'])}h{int(m['flip_horizontal'])} "
              f"rot={m['rotation_deg']:+.1f} damaged={m['damaged_spine']}")
    print(f"wrote {args.count} bundle(s) in {time.perf_counter() - t0:.1f} s")
    return EXIT_OK
