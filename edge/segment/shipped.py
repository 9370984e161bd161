"""The shipped segmentation model: written by `python -m training.export --record`."""

MODEL_FILE = "segment_sepunet.onnx"
MODEL_SHA256 = "d8417432b13d3df4ba1c3009b41343cc15d9afde62805a15b83a75f7018dc40d"
