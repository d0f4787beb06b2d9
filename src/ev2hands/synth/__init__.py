"""Synthetic two-hand event data engine: motion, scene, renderer, event simulator, dataset writer."""

from __future__ import annotations

from ev2hands._lazy import lazy_exports

_EXPORTS = {
    "simulate_events": "sensor.esim",
    "simulate_events_reference": "sensor.esim",
    "EventSimulator": "sensor.esim",
    "PinholeCamera": "render.camera",
    "rasterize": "render.raster",
    "interpolate": "render.raster",
    "face_values": "render.raster",
    "merge_meshes": "render.raster",
    "Fragments": "render.raster",
    "empty_fragments": "render.raster",
    "rgb_to_log_bayer": "render.color",
    "EVENT_DTYPE": "sensor.esim",
    "LABELED_EVENT_DTYPE": "sensor.esim",
    "MotionSequence": "motion.motion",
    "HandMotion": "motion.motion",
    "ACTIONS": "motion.actions",
    "make_action": "motion.actions",
    "Subject": "motion.subjects",
    "make_subjects": "motion.subjects",
    "split_of_subject": "motion.subjects",
    "interhand_sequences": "motion.interhand",
    "simulate_sequence": "dataset.pipeline",
    "iter_sequence": "dataset.pipeline",
    "SequenceResult": "dataset.pipeline",
    "Scene": "render.scene",
    "SceneConfig": "render.scene",
    "adaptive_sample_times": "render.sampling",
    "generate_dataset": "dataset.dataset",
}

__all__ = sorted(_EXPORTS)

__getattr__ = lazy_exports(__name__, _EXPORTS)
