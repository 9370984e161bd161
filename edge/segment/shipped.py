"""The shipped models: written by training.export.record (`--record`, `make train-spine`)."""

MODEL_FILE = "segment_sepunet.onnx"
MODEL_SHA256 = "f91cf5ad6f8011f2bd653838760b461d4927b30c53bbabb3499dd95ce96aa205"
SPINE_FILE = "spine_strip.onnx"
SPINE_SHA256 = "3e1fc7307068a57fa21008982ffcc06f9c8f78809de35e7190058e343b5c4784"
