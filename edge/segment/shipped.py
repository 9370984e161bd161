"""The shipped segmentation model: written by `python -m training.export --record`."""

MODEL_FILE = "segment_sepunet.onnx"
MODEL_SHA256 = "03524d3a5405a31f9e2e6d5dfb49dda2b8ff3715cf0bfd46f5d0d447a37b3e94"
