"""Synthetic two-hand event data engine: motion, scene, renderer, event simulator, dataset writer."""

from __future__ import annotations

from ev2hands._lazy import lazy_exports

_EXPORTS = {
    "simulate_events": "esim",
    "simulate_events_reference": "esim",
    "EventSimulator": "esim",
    "PinholeCamera": "camera",
    "rasterize": "raster",
    "interpolate": "raster",
    "face_values": "raster",
    "merge_meshes": "raster",
    "Fragments": "raster",
    "empty_fragments": "raster",
    "rgb_to_log_bayer": "color",
    "EVENT_DTYPE": "esim",
    "LABELED_EVENT_DTYPE": "esim",
    "MotionSequence": "motion",
    "HandMotion": "motion",
    "ACTIONS": "actions",
    "make_action": "actions",
    "Subject": "subjects",
    "make_subjects": "subjects",
    "split_of_subject": "subjects",
    "interhand_sequences": "interhand",
    "simulate_sequence": "pipeline",
    "iter_sequence": "pipeline",
    "SequenceResult": "pipeline",
    "Scene": "scene",
    "SceneConfig": "scene",
    "adaptive_sample_times": "sampling",
}

__all__ = sorted(_EXPORTS)

__getattr__ = lazy_exports(__name__, _EXPORTS)
