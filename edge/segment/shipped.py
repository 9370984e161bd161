"""The shipped models: written by training.export.record (`--record`, `make train-spine`)."""

MODEL_FILE = "segment_sepunet.onnx"
MODEL_SHA256 = "7a10d205aca5d24a990bb62f1ea564773cd8c6f4448658b5b9365f54b4d03131"
SPINE_FILE = "spine_strip.onnx"
SPINE_SHA256 = "3e1fc7307068a57fa21008982ffcc06f9c8f78809de35e7190058e343b5c4784"
