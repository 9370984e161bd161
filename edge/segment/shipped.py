"""The shipped models: written by training.export.record (`--record`, `make train-spine`)."""

MODEL_FILE = "segment_sepunet.onnx"
MODEL_SHA256 = "b92c1b7210d25b3ffff7a5f95243c380de4fcd568edd4fc72adc9c21b3bb7168"
SPINE_FILE = "spine_strip.onnx"
SPINE_SHA256 = "67a7c77c71bbcbee753ea5fe77409a75c7984077f814b2f6eecb18cb47b88aa2"
