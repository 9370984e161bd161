"""Segmentation of the colour image into carcass, ribs and spine (ONNX on the CPU).

The runtime never imports torch: onnxruntime runs the shipped model from
``models/``, whose SHA-256 is checked before a session is built.

Fault codes (SegmentError.code):
  model_missing        the model file does not exist or cannot be read
  model_hash_mismatch  the file's SHA-256 is not the expected one (changed or truncated): refused, never run
  model_hash_missing   a configured model file has no expected SHA-256 (no segmenter.expected_sha256, no <model>.sha256)
  model_invalid        the file is not a loadable ONNX model with the expected input and output
  image_invalid        the colour image is not an HxWx3 uint8 array of a supported size, or a depth image
                       given with it is not uint16 of its size with the colour camera's intrinsics
  inference_failed     onnxruntime raised while running the model
  segmentation_unsure  the model's mean probability over the ribs or spine it found is below the gate
                       (infer.MIN_CONFIDENCE, or the config's): such masks are never planned
"""

from __future__ import annotations

from edge.segment.errors import SegmentError
from edge.segment.infer import SPINE_PASS_SETTINGS, Segmenter, default_model_path, load_default
from edge.segment.model_file import sha256_of_file

__all__ = ["SPINE_PASS_SETTINGS", "Segmenter", "SegmentError", "default_model_path", "load_default", "sha256_of_file"]
