"""Cameras that yield frame bundles (see edge/camera/README or base.py)."""
