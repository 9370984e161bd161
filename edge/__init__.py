"""Open controller for robotic half-sheep cutting cells."""

__version__ = "0.1.0"
