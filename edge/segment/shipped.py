"""The shipped segmentation model: written by `python -m training.export --record`."""

MODEL_FILE = "segment_sepunet.onnx"
MODEL_SHA256 = "ff2703d2a01f14d475212802355d229e8a8ff7c7291e31a3baa3fa0f83116777"
