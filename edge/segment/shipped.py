"""The shipped models: written by training.export.record (`--record`, `make train-spine`)."""

MODEL_FILE = "segment_sepunet.onnx"
MODEL_SHA256 = "3ad1752e6a4eef6a9571820deac56e61eb801b8835b8ff74e276bab2cb250e08"
SPINE_FILE = "spine_strip.onnx"
SPINE_SHA256 = "3e1fc7307068a57fa21008982ffcc06f9c8f78809de35e7190058e343b5c4784"
