"""The shipped segmentation model: written by `python -m training.export --record`."""

MODEL_FILE = "segment_sepunet.onnx"
MODEL_SHA256 = "3976cc1f98aad4c8135dbdf05e01e2c014d469af8d86403ba87cdff50eb352b3"
