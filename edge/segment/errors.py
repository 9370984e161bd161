"""SegmentError: the segmentation boundary's faults (codes listed in edge/segment/__init__.py)."""

from __future__ import annotations

from edge.errors import EdgeError


class SegmentError(EdgeError):
    """The model could not be trusted or run: the cycle faults, nothing is cut."""
