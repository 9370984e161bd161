"""The shipped segmentation model: written by `python -m training.export --record`."""

MODEL_FILE = "segment_sepunet.onnx"
MODEL_SHA256 = "e10b55f00ddb0862d0d95779de3cfd52c4897cc53357bdb1e303e7d03b57e14c"
