"""Open controller for robotic half-sheep cutting cells."""

import os

# onnxruntime's telemetry keeps a device id and an event database under $HOME/.cache, which for the cell's
# service user is its state directory, and has no network to reach here: off before onnxruntime is imported
os.environ.setdefault("ORT_DISABLE_TELEMETRY", "1")

__version__ = "0.1.0"
