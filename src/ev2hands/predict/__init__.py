"""Streaming two-hand tracker: windows, network, presence, smoothing, exports, videos (docs/tracking.md)."""

from __future__ import annotations

from ev2hands._lazy import lazy_exports

_EXPORTS = {
    "OneEuroFilter": "filters",
    "ConstantVelocityKalman": "filters",
    "PoseSmoother": "filters",
    "SmoothingConfig": "filters",
    "CameraSpec": "camera",
    "CameraMapping": "camera",
    "StreamWindower": "windowing",
    "Tracker": "tracker",
    "TrackResult": "tracker",
    "TrackBatch": "tracker",
    "track_recording": "api",
    "TrackOutputs": "api",
    "synthetic_test_recording": "api",
    "SyntheticRecording": "api",
    "load_predictions": "outputs",
    "write_video": "video",
}

__all__ = sorted(_EXPORTS)

__getattr__ = lazy_exports(__name__, _EXPORTS)
