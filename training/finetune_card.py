"""The model card and the before/after table that `edge finetune` writes (``training.finetune``): text from
the run's record alone, so a record is rendered again without torch or the models.
"""

from __future__ import annotations

from pathlib import Path

from edge.planner.types import CURVES, KEYPOINTS
from edge.segment.evaluate import CLASSES, TOLERANCE_MM, summarise
from edge.segment.infer import DEFAULT_FLIPS


def _pct(v: float | None) -> str:
    return "–" if v is None else f"{v * 100:.1f} %"


def figures_table(columns: dict[str, dict]) -> str:
    """Markdown table: one column per (name -> summarise()'s summary), IoU and the plan figures as rows."""
    names, sums = list(columns), list(columns.values())
    tol = f"{TOLERANCE_MM:.0f} mm"

    def row(label: str, values, fmt=_pct) -> str:
        return f"| {label} | " + " | ".join(fmt(v) for v in values) + " |"

    out = ["| | " + " | ".join(names) + " |", "|---|" + "---|" * len(names),
           row("bundles planned from truth", [s["planned_from_truth"] for s in sums], str)]
    out += [row(f"{c} IoU (mean)", [s["iou"][c] for s in sums]) for c in CLASSES]
    absent = [sum((s.get("class_absent") or {}).values()) for s in sums]
    if any(absent):  # a bundle whose truth lacks a class has no IoU for it
        out.append(row("bundles left out of a class's IoU (the truth lacks it)", absent, str))
    out += [row(f"whole plans within {tol}", [s["plans_within_tolerance"] for s in sums]),
            row(f"key points within {tol} (one by one)", [s["keypoints_within_tolerance"] for s in sums]),
            row(f"curves within {tol} (one by one)", [s["curves_within_tolerance"] for s in sums])]
    loc = [s.get("located_rate") or {} for s in sums]
    out += [row(f"  {k}", [l.get(k) for l in loc]) for k in CURVES + KEYPOINTS]
    noise = [s.get("truth_noise") or {} for s in sums]
    out += [row("control: truth + the spec's 0.7 px noise, whole plans", [n.get("plans_within_tolerance") for n in noise]),
            row("control: truth + the spec's 0.7 px noise, curves", [n.get("curves_within_tolerance") for n in noise]),
            row("control: truth masks ±1 px, whole plans", [(s.get("truth_one_px") or {}).get("success_rate") for s in sums])]
    refused = [s.get("refused_unsure", 0) for s in sums]
    if any(refused):
        out.append(row("refused by the confidence gate", refused, str))
    return "\n".join(out)


def tables_of(facts: dict) -> tuple[dict[str, str], dict[str, str]]:
    """The card's sections (their titles) and before/after tables, from a record with its 'before' and
    'after' figures; with --test bundles, one more for all the plant's unseen bundles together."""
    held, tests = facts["held_out"], facts["test"]
    before, after = facts["before"], facts["after"]
    sections = {"held_out": f"Held-out bundles ({len(held)}: {', '.join(Path(b).name for b in held)})",
                "test": f"Test bundles ({len(tests)}: {', '.join(Path(b).name for b in tests)}), never trained on"}
    tables = {g: figures_table({"before (base)": before[g]["summary"], "after (fine-tuned)": after[g]["summary"]})
              for g in before}
    if tests:
        tables["all"] = figures_table({
            "before (base)": summarise(before["held_out"]["rows"] + before["test"]["rows"]),
            "after (fine-tuned)": summarise(after["held_out"]["rows"] + after["test"]["rows"])})
        sections["all"] = f"All unseen bundles of the plant ({len(held) + len(tests)}: held-out and test together)"
    return sections, tables


def card_of_record(facts: dict) -> str:
    """The card.md that a run (or a rescore) with this finetune.json wrote."""
    return card(facts, *tables_of(facts))


def _ends_words(ends: dict | None) -> str:
    """The card's account of the spine ends' extension the model file carries."""
    if ends is None:
        return "not carried on (a run from before `edge finetune` chose a length)"
    how = "the cell carries the spine's two ends on along its axis by this much (`edge/segment/spine_ends.py`, " \
          "recorded in the model file, with the depth only)"
    if ends["chosen"] == "given":
        return (f"{ends['mm']:g} mm, given with `--spine-end-mm`: {how}" if ends["mm"] > 0 else
                "0 mm, given with `--spine-end-mm`: not carried on (the model file records no length)")
    grid = ", ".join(f"{r['mm']:g} mm {r['plans']}/{r['curves']}" for r in ends["grid"])
    return (f"{ends['mm']:g} mm: {how}; chosen on the {ends['bundles']} training bundles planned from their truth, "
            f"the most whole plans within {TOLERANCE_MM:.0f} mm, then curves, key points, the shorter (whole plans / "
            f"curves by length: {grid}), before any held-out figure")


def card(f: dict, sections: dict[str, str], tables: dict[str, str]) -> str:
    sp = f.get("spine_model")
    # the segment network's part of the budget; a record from before the share was recorded has the strip
    # stage's own budget, and one from before the strip stage had neither
    strip_min = f["minutes_budget"] * f["strip_share"] if "strip_share" in f else (sp["budget_s"] / 60 if sp else 0.0)
    seg_min = f["minutes_budget"] - strip_min
    lines = [
        "# Model card: a site-adapted segmenter (`edge finetune`)", "",
        "| | |", "|---|---|",
        f"| file | `{f['model']['file']}` |",
        f"| SHA-256 | `{f['model']['sha256']}` (also in `{f['model']['file']}.sha256`) |",
        f"| base weights | `{f['base']['file']}`, SHA-256 `{f['base']['sha256']}`; 'before' figures: {f['base']['before_model']} |",
        f"| training | {f['steps']} steps of {f['batch']} ({f['samples']} augmented samples) in {seg_min:.1f} min of the "
        f"{f['minutes_budget']:g} min budget (the schedule on the clock; {f['samples'] / (60 * seg_min):.1f} samples/s), "
        f"{f['train_s'] / 60:.1f} min with the final pick and export, {f['total_s'] / 60:.1f} min for the whole command"
        + (f"; load average {f['load_average']} on this 2-core machine" if "load_average" in f else "") + " |",
        f"| recipe | `training.train` on the bundles only: AdamW peak lr {f['lr']:g}, warm-up {f['warmup']}, cosine on the "
        f"wall clock, EMA {f['ema']}, final pick `{f['final_pick']}` (live vs EMA, the EMA's BatchNorm re-estimated unless frozen, on the "
        f"training bundles), seed {f['seed']}, loss `{f.get('loss', 'ce_dice')}` (`training/losses.py`), "
        f"frozen from the base: `{f.get('freeze', 'none')}`, full resolution "
        f"(512×288), the project's augmentation (`training/augment.py`) |",
    ]
    if sp:  # a record from before the strip batch was recorded: it was 8 then
        lines.append(f"| spine pass | `{sp['file']}`, SHA-256 `{sp['sha256']}` (also in `{sp['file']}.sha256`): the strip "
                     f"network `{sp['base']}` adapted on {sp['strips']} strips cut around the training bundles' truth spines, "
                     f"{sp['steps']} steps of {sp.get('batch', 8)} in {sp['train_s'] / 60:.1f} min ({sp['budget_s'] / 60:.1f} min budget), "
                     f"peak lr {sp['lr']:g}, {sp['end_share']:.0%} of the windows on the band's ends; spine IoU on "
                     f"those strips {sp['iou_training_strips'][0]:.3f} before, {sp['iou_training_strips'][1]:.3f} after |")
    else:
        lines.append("| spine pass | none adapted (`--strip-share 0`, or no spine in the training bundles): off for this model |")
    lines.append(f"| spine ends | {_ends_words(f.get('spine_ends'))} |")
    if f["command"]:
        lines.append(f"| command | `{f['command']}` |")
    lines += ["", "## Data", ""]
    if f["note"]:
        lines += [f["note"], ""]
    lines += [f"- trained on ({len(f['trained_on'])}): " + ", ".join(f"`{b}`" for b in f["trained_on"]),
              f"- held out by `edge finetune` itself ({len(f['held_out'])}; a quarter, spread through the name order): "
              + ", ".join(f"`{b}`" for b in f["held_out"])]
    if f["test"]:
        lines.append(f"- test bundles, never trained on ({len(f['test'])}): " + ", ".join(f"`{b}`" for b in f["test"]))
    lines += ["", "## Figures", "",
              f"The plans from the model's masks against the plans from the truth masks on the same bundle "
              f"(`edge.segment.evaluate`): a plan is within {TOLERANCE_MM:.0f} mm when all key points and curves are; "
              "curves and key points are also counted one by one; a bundle whose truth masks the planner itself refuses "
              "is not counted. Segmented as the cell does by default (edges refined, the body from the depth, "
              f"flips {DEFAULT_FLIPS}, the spine pass on for the shipped model, also one since replaced (a base from git), "
              "with the adapted strip network for the adapted model (where the run made one), and off for any other "
              "(a base given as other weights), as `[segmenter] spine_pass = \"auto\"` has it); a bundle that the cell's confidence gate "
              "would refuse counts as a miss (nothing would be cut). Curves are compared in x-y of the robot base "
              "frame, key points in 3-D (CUTTING.md's Conditioning). The controls plan the truth masks eroded, and "
              "dilated, by one pixel and compare them the same way: about the best that the criterion lets any "
              "segmenter reach on these bundles; so does the spec's noise model (0.7 px of smooth boundary noise, "
              "`edge.segment.mask_noise`), the limit CUTTING.md states for the planner." + (f" Scored {f['scored']}." if "scored" in f else ""), ""]
    for g, text in tables.items():
        lines += [f"**{sections[g]}**", "", text, ""]
    lines += ["## Using it", "",
              "In `cell.toml`: `[segmenter] model_path = \".../model.onnx\"` and, where the run adapted the strip network, "
              "`spine_model_path = \".../spine_strip.onnx\"`; the cell refuses to start unless each file's "
              "SHA-256 is the one in its `.sha256` file (or `expected_sha256` for the model). The confidence gate's defaults "
              "(`min_rib_confidence`, `min_spine_confidence`) were set for the shipped model; check them on the "
              "plant's captures. Re-score with `edge eval-model --model model.onnx "
              + ("--spine-model spine_strip.onnx " if sp else "") + "--bundles DIR...` and check a plan with `edge plan "
              "BUNDLE --model model.onnx" + (" --spine-model spine_strip.onnx" if sp else "") + "`: as the cell segments. "
              "The length for the spine's ends, where the run chose one, is inside `model.onnx` and needs the depth "
              "(`use_depth`, on by default).", ""]
    return "\n".join(lines)
