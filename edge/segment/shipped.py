"""The shipped models: written by training.export.record (`--record`, `make train-spine`)."""

MODEL_FILE = "segment_sepunet.onnx"
MODEL_SHA256 = "32e21e43a3ac5735fc5c760dca21c9fd0df885610deba71b60bb99fffd3c9b4e"
SPINE_FILE = "spine_strip.onnx"
SPINE_SHA256 = "885897ee56823c134d7825eb1459d277f45fa7f661db991ffb774009c7d2cb4d"
