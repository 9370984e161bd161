"""A segmentation call reuses the memory the last one freed (infer.keep_freed_memory)."""

from __future__ import annotations

import resource

from edge.bundle import read_bundle
from edge.segment.infer import keep_freed_memory


def test_a_call_reuses_the_memory_the_last_one_freed(segmenter, sample_bundles):
    """Without the tuning glibc unmaps each large array when it is freed: about 1,600 page faults a
    call at 1280x720, a tenth of its CPU; with it, none once the first calls have run."""
    assert keep_freed_memory()  # glibc (the cell's platform): the tuning is in force
    b = read_bundle(sample_bundles[0])
    for _ in range(3):
        segmenter.labels(b.color_bgr, b.depth_mm, b.camera)
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(5):
        segmenter.labels(b.color_bgr, b.depth_mm, b.camera)
    faults = (resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before) / 5
    assert faults < 100, faults
