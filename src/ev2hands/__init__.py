"""ev2hands: 3D two-hand tracking from a single event camera."""

__version__ = "0.1.0"
