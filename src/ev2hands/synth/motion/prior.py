"""A continuous pose prior around the procedural action library (per clip, seeded).

:func:`repose` takes an action's nominal :class:`~ev2hands.synth.motion.actions.ActionSpec` and re-poses it
before the separation and in-view calibration of :func:`~ev2hands.synth.motion.actions.make_action`, so the
clip keeps the action's placement, its rigid motion and its plausibility guarantees but holds a pose drawn
from a continuous distribution instead of one of 8 near-fixed finger poses:

* **Key-pose mixture in PCA space.** Per hand, the finger pose is ``w·a + (1 − w)·b + N(0, pca_std²)``, where
  ``a`` is the action's own pose at a random time, ``b`` the pose of a random *other* action of the library
  at a random time (its nominal spec, drawn from the same rng), ``w ~ U(0, 1)``; clipped so that
  ``|pose| + articulation`` stays within ``PCA_LIMIT``.
* **Finger articulation.** The action's finger curves are replaced by random sums of sinusoids of amplitude
  ``articulation`` (PCA units) at ``articulation_hz``, so even a short clip moves its fingers.
* **Wrist rotation.** Each hand's rest frame is turned about its wrist by a random rotation, axis uniform on
  the sphere, angle uniform in ``[0, wrist_rotation_deg]`` (the hands independently).
* **Speed.** Every curve of the action (wrist path, rotation, fingers) plays ``speed`` times faster (all
  frequencies multiplied; ``speed`` uniform in its range), so a short clip holds more motion and so more
  events: the adaptive sub-frame sampler then takes steps of its ``max_px`` bound instead of its
  ``max_step_us`` cap, and every rendered sub-frame yields events.

Subject shape comes from the subject (``size.splits.<split>.num_subjects``: one subject per clip gives one
shape per clip).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import replace
from typing import Any

import numpy as np

__all__ = ["PRIOR_KEYS", "check_prior", "repose"]

PRIOR_KEYS: dict[str, Any] = {
    "pca_std": 0.7,
    "articulation": [0.2, 0.6],
    "articulation_hz": [1.0, 4.0],
    "wrist_rotation_deg": 40.0,
    "speed": [1.0, 1.0],
}
"""Keys of the pose prior (``variety.prior_*`` in ``conf/generate.yaml``) with their defaults."""


def check_prior(cfg: Mapping[str, Any] | None) -> dict[str, Any]:
    """``cfg`` completed with :data:`PRIOR_KEYS`; unknown keys or bad ranges → ``ValueError``."""
    cfg = dict(cfg or {})
    unknown = sorted(set(cfg) - set(PRIOR_KEYS))
    if unknown:
        raise ValueError(f"pose prior: unknown keys {unknown}; valid keys are {sorted(PRIOR_KEYS)}")
    out = {**PRIOR_KEYS, **cfg}
    for key in ("articulation", "articulation_hz", "speed"):
        lo, hi = (float(v) for v in out[key])
        if not 0 <= lo <= hi:
            raise ValueError(f"pose prior: {key} must be a range [lo, hi] with 0 <= lo <= hi, got {out[key]}")
    if float(out["pca_std"]) < 0 or not 0 <= float(out["wrist_rotation_deg"]) <= 180:
        raise ValueError("pose prior: pca_std >= 0 and wrist_rotation_deg in [0, 180] required")
    return out


def _random_rotation_matrices(rng: np.random.Generator, max_angle_rad: float) -> np.ndarray:
    """``(2, 3, 3)``: axes uniform on the sphere, angles uniform in ``[0, max_angle_rad]``."""
    from ev2hands.synth.motion.motion import rotvec_to_matrix

    axis = rng.normal(size=(2, 3))
    axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
    angle = rng.uniform(0.0, max_angle_rad, size=(2, 1))
    return rotvec_to_matrix(axis * angle)


def repose(
    spec: Any,
    rng: np.random.Generator,
    cfg: Mapping[str, Any],
    other_key_pose: Callable[[np.random.Generator], np.ndarray],
) -> Any:
    """The action spec re-posed by the prior (module docstring); ``cfg`` checked by :func:`check_prior`.

    ``other_key_pose(rng)`` returns the ``(2, A)`` finger pose of a random other action at a random time.
    Every draw is made in a fixed order.
    """
    from ev2hands.synth.motion.actions import PCA_LIMIT, Sinusoids

    c = check_prior(cfg)
    dims = spec.pca0.shape[-1]
    own = spec.pca0 + spec.pca(np.array([rng.uniform(0.0, 10.0)]))[0]
    other = other_key_pose(rng)
    weight = rng.uniform(0.0, 1.0, size=(2, 1))
    pose = weight * own + (1.0 - weight) * other + rng.normal(0.0, float(c["pca_std"]), size=(2, dims))
    amplitude = rng.uniform(*(float(v) for v in c["articulation"]), size=(2, 1, dims))
    lo, hi = (max(float(v), 1e-6) for v in c["articulation_hz"])
    fingers = Sinusoids.random(rng, dims, 1.0, (lo, hi), terms=2)
    fingers = Sinusoids(fingers.amplitude * amplitude, fingers.frequency_hz, fingers.phase)
    room = np.maximum(PCA_LIMIT - fingers.bound, 0.0)
    pose = np.clip(pose, -room, room)
    turn = _random_rotation_matrices(rng, np.deg2rad(float(c["wrist_rotation_deg"])))
    speed = float(rng.uniform(*(float(v) for v in c["speed"])))

    def faster(curve: Sinusoids) -> Sinusoids:
        return Sinusoids(curve.amplitude, curve.frequency_hz * speed, curve.phase)

    return replace(
        spec,
        frame0=spec.frame0 @ turn,
        rotation=faster(spec.rotation),
        position=faster(spec.position),
        pca0=pose,
        pca=faster(fingers),
    )
