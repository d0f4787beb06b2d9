"""Scene variety of real recordings on top of any procedural action (per sequence, seeded).

:func:`apply_variety` wraps a :class:`~ev2hands.synth.motion.actions.ProceduralMotion` in a
:class:`VariedMotion` that, drawn per sequence from the ``variety`` config:

* **no hand**: both hands are absent for the whole sequence (``present`` false for both, parameters zero):
  only the background, the distractors, flicker and sensor noise make events, all labelled background or
  noise, so that presence learns "no hand" (the scene then always has a distractor, moving faster:
  ``SceneConfig.hand_free_distractor_speed_mps``);
* **single hand**: one hand (left or right, 50/50) is absent for the whole sequence (``present`` false,
  its parameters zero — as an InterHand2.6M frame without that hand);
* **viewpoint**: the camera looks at the hands from another direction — the hands are turned rigidly about
  their mean wrist position by a rotation of ``tilt`` (about the camera x axis; positive = the camera looks
  down on the hands, as from above a table), ``yaw`` (y axis) and ``roll`` (z axis), degrees;
* **distance**: the pair is moved along the viewing ray by ``distance_scale`` (> 1: farther, smaller);
* **slower motion**: the action plays at ``speed`` (< 1) of its native speed;
* **pauses**: the motion slows smoothly (40 ms raised-cosine ramp) to a standstill, stays still for
  ``pause_s`` seconds and resumes, centred at a uniform random time;
* **pose prior**: with ``prior_probability`` the action is re-posed by the continuous pose prior of
  :mod:`ev2hands.synth.motion.prior` (settings ``prior``), inside ``make_action`` (before its calibration).

The transform changes the motion itself, so the rendered hands and the GT (joints, MANO parameters,
``present``) stay aligned. After the transform the pair is pushed back along the optical axis if needed to
keep every vertex inside the DAVIS346 image (as ``make_action(keep_in_view=True)``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ev2hands.synth.motion.motion import (
    MotionSequence,
    continuous_rotvec,
    matrix_to_rotvec,
    rotvec_to_matrix,
    unwrap_rotvec,
)

__all__ = ["VARIETY_KEYS", "VariedMotion", "apply_variety", "draw_variety", "rotation_xyz"]

VARIETY_KEYS = {
    "enabled": None,
    "single_hand_probability": 0.0,
    "view_probability": 0.0,
    "view_tilt_deg": [0.0, 0.0],
    "view_yaw_deg": [0.0, 0.0],
    "view_roll_deg": [0.0, 0.0],
    "distance_scale": [1.0, 1.0],
    "slow_probability": 0.0,
    "speed": [1.0, 1.0],
    "pause_probability": 0.0,
    "pause_s": [0.0, 0.0],
    "hand_free_probability": 0.0,
    "prior_probability": 0.0,
    "prior": {},
}
"""Keys of the ``variety`` config node with their neutral values (no variety)."""

_RATE_HZ = 1000.0  # time-warp and orientation-continuity grid
PAUSE_RAMP_S = 0.04
"""Length of the smooth slow-down before and speed-up after a pause (s)."""


def rotation_xyz(tilt_deg: float, yaw_deg: float, roll_deg: float) -> np.ndarray:
    """``R = Rz(roll) · Ry(yaw) · Rx(tilt)`` (3, 3), angles in degrees, camera frame (x right, y down)."""
    a, b, c = (math.radians(v) for v in (tilt_deg, yaw_deg, roll_deg))
    rx = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
    ry = np.array([[math.cos(b), 0, math.sin(b)], [0, 1, 0], [-math.sin(b), 0, math.cos(b)]])
    rz = np.array([[math.cos(c), -math.sin(c), 0], [math.sin(c), math.cos(c), 0], [0, 0, 1]])
    return rz @ ry @ rx


def _check(cfg: Mapping[str, Any]) -> dict[str, Any]:
    unknown = sorted(set(cfg) - set(VARIETY_KEYS))
    if unknown:
        raise ValueError(f"variety config: unknown keys {unknown}; valid keys are {sorted(VARIETY_KEYS)}")
    out = dict(VARIETY_KEYS)
    out.update(cfg)
    for key, neutral in VARIETY_KEYS.items():
        value = out[key]
        if key.endswith("_probability"):
            if not 0.0 <= float(value) <= 1.0:
                raise ValueError(f"variety.{key} must lie in [0, 1], got {value}")
        elif key == "prior":
            from ev2hands.synth.motion.prior import check_prior

            check_prior(value)
        elif isinstance(neutral, list):
            if not (
                isinstance(value, (list, tuple)) and len(value) == 2 and float(value[0]) <= float(value[1])
            ):
                raise ValueError(f"variety.{key}: expected a range [lo, hi] with lo <= hi, got {value!r}")
    if float(out["distance_scale"][0]) <= 0 or float(out["speed"][0]) <= 0 or float(out["pause_s"][0]) < 0:
        raise ValueError("variety: distance_scale and speed must be > 0, pause_s >= 0")
    return out


def draw_variety(cfg: Mapping[str, Any], seed: np.random.SeedSequence | int) -> dict[str, Any]:
    """One sequence's variety: ``hand_free`` (both hands absent), ``absent_hand`` (None, 0 left, 1 right),
    ``tilt/yaw/roll_deg``, ``distance_scale``, ``speed``, ``pause_s``, ``pause_at`` (share of the duration),
    ``prior`` (re-pose by the pose prior).

    Every draw is made whether or not it is used (a fixed order), so one probability never shifts others;
    the draws added later (``hand_free``, ``prior``) come after the first twelve, which are unchanged.
    """
    c = _check(cfg)
    u = np.random.default_rng(seed).random(14)

    def span(key: str, x: float) -> float:
        lo, hi = (float(v) for v in c[key])
        return lo + (hi - lo) * x

    view = u[2] < float(c["view_probability"])
    tilt = span("view_tilt_deg", u[3]) if view else 0.0
    yaw = span("view_yaw_deg", u[4]) if view else 0.0
    roll = span("view_roll_deg", u[5]) if view else 0.0
    hand_free = bool(u[12] < float(c["hand_free_probability"]))
    return {
        "hand_free": hand_free,
        "absent_hand": (
            int(u[1] < 0.5) if u[0] < float(c["single_hand_probability"]) and not hand_free else None
        ),
        "tilt_deg": tilt,
        "yaw_deg": yaw,
        "roll_deg": roll,
        "distance_scale": span("distance_scale", u[6]),
        "speed": span("speed", u[8]) if u[7] < float(c["slow_probability"]) else 1.0,
        "pause_s": span("pause_s", u[10]) if u[9] < float(c["pause_probability"]) else 0.0,
        "pause_at": float(u[11]),
        "prior": bool(u[13] < float(c["prior_probability"])),
    }


class VariedMotion(MotionSequence):
    """A procedural motion seen under :func:`draw_variety`'s draw (see the module docstring).

    ``inner`` must provide ``_evaluate`` and ``geometry.j0`` (a :class:`ProceduralMotion`). The stamped
    duration is the inner one (slower playback shows less of the action, not a longer sequence).
    """

    def __init__(self, inner: Any, variety: Mapping[str, Any], push_z: float = 0.0) -> None:
        super().__init__(
            action=inner.action,
            subject_id=inner.subject_id,
            num_pca_comps=inner.num_pca_comps,
            native_duration_s=inner.native_duration_s,
            time_scale=inner.time_scale,
        )
        self.inner = inner
        self.variety = dict(variety)
        self.push_z = float(push_z)
        self.rotation = rotation_xyz(variety["tilt_deg"], variety["yaw_deg"], variety["roll_deg"])
        duration = self.native_duration_s
        count = max(2, math.ceil(duration * _RATE_HZ) + 1)
        self._grid = np.linspace(0.0, duration, count)
        self._tau = self._warp_grid(self._grid)
        _, _, _, transl0, _ = inner._evaluate(np.zeros(1))
        self.j0 = np.asarray(inner.geometry.j0, dtype=np.float64)
        self.pivot = (transl0[0] + self.j0).mean(axis=0)  # mean wrist position at t = 0 (camera frame)
        go, *_ = inner._evaluate(self._tau)
        self._reference = unwrap_rotvec(matrix_to_rotvec(self.rotation[None, None] @ rotvec_to_matrix(go)))

    def _warp_grid(self, t: np.ndarray) -> np.ndarray:
        """Inner motion time τ(t) on the grid: ``speed · ∫ (1 − w(t')) dt'`` with a flat-top pause window
        ``w`` (1 for ``pause_s`` seconds, raised-cosine ramps of :data:`PAUSE_RAMP_S` on both sides)."""
        speed = float(self.variety["speed"])
        rate = np.full(len(t), speed)
        pause = float(self.variety["pause_s"])
        if pause > 0:
            center = float(self.variety["pause_at"]) * self.native_duration_s
            d = np.abs(t - center) - 0.5 * pause
            w = np.where(d <= 0, 1.0, 0.5 * (1.0 + np.cos(np.pi * np.clip(d / PAUSE_RAMP_S, 0.0, 1.0))))
            rate *= 1.0 - w
        tau = np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * np.diff(t))])
        return np.minimum(tau, self.inner.native_duration_s)

    def _evaluate(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        tau = np.interp(t_s, self._grid, self._tau)
        go, pose, betas, transl, present = self.inner._evaluate(tau)
        r = self.rotation
        scale = float(self.variety["distance_scale"])
        root = r[None, None] @ rotvec_to_matrix(go)
        ref = np.stack(
            [np.interp(t_s, self._grid, self._reference[:, h, a]) for h in range(2) for a in range(3)]
        )
        reference = ref.T.reshape(len(t_s), 2, 3)
        go = continuous_rotvec(matrix_to_rotvec(root), reference)
        # v' = R (v − c) + k c (+ push): the wrist joint j0 + transl moves like any point
        wrist = transl + self.j0[None]
        wrist = (wrist - self.pivot) @ r.T + scale * self.pivot
        wrist[..., 2] += self.push_z
        transl = wrist - self.j0[None]
        present = present.copy()
        absent = self.variety.get("absent_hand")
        hands = [0, 1] if self.variety.get("hand_free") else [] if absent is None else [int(absent)]
        for hand in hands:
            present[:, hand] = False
            go[:, hand] = 0.0
            pose[:, hand] = 0.0
            transl[:, hand] = 0.0
        return go, pose, betas, transl, present


def apply_variety(
    motion: Any, cfg: Mapping[str, Any], seed: np.random.SeedSequence | int, models: Sequence[Any]
) -> Any:
    """``motion`` under a per-sequence variety draw (or ``motion`` itself when the draw changes nothing)."""
    from ev2hands.synth.motion.actions import _CALIBRATION_RATE_HZ, _depth_to_fit
    from ev2hands.synth.motion.motion import hand_meshes

    v = draw_variety(cfg, seed)
    neutral = (
        not v["hand_free"]
        and v["absent_hand"] is None
        and v["tilt_deg"] == v["yaw_deg"] == v["roll_deg"] == 0.0
        and v["distance_scale"] == 1.0
        and v["speed"] == 1.0
        and v["pause_s"] == 0.0
    )
    if neutral:
        return motion
    varied = VariedMotion(motion, v)
    count = max(2, math.ceil(varied.native_duration_s * _CALIBRATION_RATE_HZ) + 1)
    go, pose, betas, transl, present = varied._evaluate(np.linspace(0.0, varied.native_duration_s, count))
    verts = hand_meshes(models, go, pose, betas, transl)[0][:, present[0]]
    push = _depth_to_fit(verts) if verts.size else 0.0
    return VariedMotion(motion, v, push) if push > 0 else varied
