"""The project's own synthetic carcass generator.

``generate_scene(seed)`` returns a ``FrameBundle`` of a half-carcass on the
cutting table in the canonical anatomy of CUTTING.md, brought into any of the
four orientations, rotated, scaled, lit and seen by a Kinect-like camera,
with truth masks and noise-free depth. Deterministic by seed.
"""

from edge.synth.params import DAMAGED_SHARE, GENERATOR_VERSION, SceneParams, draw_params
from edge.synth.scene import generate_scene

__all__ = ["DAMAGED_SHARE", "GENERATOR_VERSION", "SceneParams", "draw_params", "generate_scene"]
