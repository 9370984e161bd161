"""The shipped segmentation model: written by `python -m training.export --record`."""

MODEL_FILE = "segment_sepunet.onnx"
MODEL_SHA256 = "32e21e43a3ac5735fc5c760dca21c9fd0df885610deba71b60bb99fffd3c9b4e"
