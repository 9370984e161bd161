"""edge finetune's choice of how far a site model carries the spine's ends on (training.spine_end_choice)."""

from __future__ import annotations

from edge.segment import default_model_path
from training.spine_end_choice import best_of, choose


def _row(mm, plans, curves, keypoints):
    return {"mm": mm, "plans": plans, "curves": curves, "keypoints": keypoints}


def test_the_most_plans_then_curves_then_key_points_then_the_shorter():
    grid = [_row(0, 10, 68, 94), _row(2, 11, 68, 95), _row(4, 11, 70, 95), _row(6, 11, 70, 95), _row(8, 9, 70, 99)]
    assert best_of(grid)["mm"] == 4  # 2 has fewer curves, 6 ties and is longer, 8 fewer plans
    assert best_of([_row(0, 5, 30, 40), _row(3, 5, 30, 41)])["mm"] == 3
    assert best_of([_row(0, 5, 30, 40), _row(3, 5, 30, 40)])["mm"] == 0  # nothing gained: nothing moves


def test_a_length_far_past_the_plants_convention_loses_what_the_masks_had(sample_bundles):
    """Scored on real masks and plans: 25 mm moves P4 and P5 past the tolerance on every sample."""
    got = choose(default_model_path(), None, sample_bundles[:2], grid_mm=(0, 25))
    assert got["bundles"] == 2 and [r["mm"] for r in got["grid"]] == [0, 25]
    none, far = got["grid"]
    assert far["keypoints"] <= none["keypoints"] - 2 and far["spine_iou"] < none["spine_iou"]
    assert got["mm"] == 0
