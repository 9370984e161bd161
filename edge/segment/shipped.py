"""The shipped segmentation model: written by `python -m training.export --record`."""

MODEL_FILE = "segment_sepunet.onnx"
MODEL_SHA256 = "4de57b272e434971dc67654b445fdeb2708e5f721aa4e7d04453bd8ec7e209b0"
