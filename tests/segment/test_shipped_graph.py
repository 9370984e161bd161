"""The shipped networks' graphs as onnxruntime runs them: the decoder's upsampling stays in the blocked
layout of the convolutions (a constant factor of two, training/export.py), which is 2.5 ms of each 512x288
pass on 2 cores. A graph exported with the size taken from a tensor's shape runs it apart, with layout
conversions around it."""

from __future__ import annotations

import collections
import json

import numpy as np
import onnxruntime as ort
import pytest

from edge.segment import spine_strip
from edge.segment.infer import _shipped_spine, default_model_path


def _kernel_ops(path, shape, tmp_path) -> collections.Counter:
    so = ort.SessionOptions()
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL  # as edge.segment.infer._session
    so.intra_op_num_threads = 1
    so.enable_profiling = True
    so.profile_file_prefix = str(tmp_path / "ort")
    sess = ort.InferenceSession(str(path), sess_options=so, providers=["CPUExecutionProvider"])
    sess.run(None, {sess.get_inputs()[0].name: np.zeros(shape, np.float32)})
    events = json.loads(open(sess.end_profiling()).read())
    return collections.Counter(e["args"]["op_name"] for e in events
                               if e.get("cat") == "Node" and e["name"].endswith("_kernel_time"))


@pytest.mark.parametrize("which", ["segment", "spine strip"])
def test_the_upsampling_runs_in_the_blocked_layout(which, tmp_path):
    path, shape = ((default_model_path(), (1, 3, 288, 512)) if which == "segment"
                   else (_shipped_spine()[0], (1, 3, spine_strip.STRIP_HEIGHT_PX, 320)))
    ops = _kernel_ops(path, shape, tmp_path)
    assert ops["ReorderInput"] > 0, f"onnxruntime used no blocked layout on this CPU: {dict(ops)}"
    # the decoder's three: the first follows the gated context's product, which stays in plain layout
    assert ops["Upsample"] == 2 and ops["Resize"] == 1, dict(ops)
