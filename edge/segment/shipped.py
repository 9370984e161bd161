"""The shipped models: written by training.export.record (`--record`, `make train-spine`)."""

MODEL_FILE = "segment_sepunet.onnx"
MODEL_SHA256 = "f11a749cdc1443474224771e86da514c3fdb921f6235c9099c4add33b2addc14"
SPINE_FILE = "spine_strip.onnx"
SPINE_SHA256 = "3e1fc7307068a57fa21008982ffcc06f9c8f78809de35e7190058e343b5c4784"
