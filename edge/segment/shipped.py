"""The shipped models: written by training.export.record (`--record`, `make train-spine`)."""

MODEL_FILE = "segment_sepunet.onnx"
MODEL_SHA256 = "26e1d35a968c560bcbb752bde8b5b3b1256e57c6bf8186588d2a1b35163ebd31"
SPINE_FILE = "spine_strip.onnx"
SPINE_SHA256 = "3e1fc7307068a57fa21008982ffcc06f9c8f78809de35e7190058e343b5c4784"
