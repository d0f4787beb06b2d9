"""Procedural library of the 8 Ev2Hands-R actions as smooth, plausible two-hand motions in real time.

Every action is built from sums of sinusoids (C∞ in time) for: the wrist position (camera frame), a local
rotation of each hand about its own wrist (axis-angle in the hand frame, composed with rotation matrices and
converted to a continuous axis-angle), and the first ``min(P, 6)`` PCA finger coefficients (|c| ≤
``PCA_LIMIT``). The performer faces the camera: the right hand is on the image left (x < 0).

Hand frame (per side, measured on the hand model at the subject's shape): ``f`` = wrist → middle-finger
MCP, ``n`` = palm normal (out of the palm), ``s = f × n``. Hands are kept apart by a separating plane: after
building the nominal motion, both hands are shifted by a constant offset along a separation axis so that,
on a dense time grid, every vertex of one hand lies at least ``margin`` beyond every vertex of the other
(this is a sufficient condition for no interpenetration). ``clap`` places the closest approach exactly at
``contact_gap``; ``intersection`` drives the hands ``penetration`` metres into each other on purpose.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ev2hands.synth.motion.motion import (
    MotionSequence,
    continuous_rotvec,
    hand_meshes,
    matrix_to_rotvec,
    rotvec_to_matrix,
    unwrap_rotvec,
)
from ev2hands.synth.motion.subjects import Subject

__all__ = [
    "ACTIONS",
    "DAVIS346_K",
    "DAVIS346_SIZE",
    "PCA_LIMIT",
    "HandGeometry",
    "ProceduralMotion",
    "Sinusoids",
    "default_hand_models",
    "hand_geometry",
    "make_action",
]

ACTIONS = (
    "palm_wave",
    "dorsal_wave",
    "wrist_rotation",
    "articulation",
    "clap",
    "intersection",
    "occlusion",
    "free_style",
)

#: Bound on every generated PCA coefficient (the network predicts the first 6; MANO poses within ±2 look
#: natural).
PCA_LIMIT = 2.0
#: Number of PCA coefficients the actions animate (the rest stay 0 = mean pose).
NUM_ANIMATED_PCA = 6
#: DAVIS346 pinhole intrinsics (vertical FoV 30°) and (width, height), used to place hands in view.
DAVIS346_K = np.array([[485.17, 0.0, 173.0], [0.0, 485.17, 130.0], [0.0, 0.0, 1.0]])
DAVIS346_SIZE = (346, 260)

_CALIBRATION_RATE_HZ = 60.0
_REFERENCE_RATE_HZ = 100.0
_LEFT, _RIGHT = 0, 1


@dataclass(frozen=True, eq=False)
class Sinusoids:
    """Per-hand sums of sinusoids: ``value(t)[h,d] = Σ_k amplitude·sin(2π·frequency·t + phase)``.

    Arrays ``(2, K, D)``; amplitudes in the unit of the curve, frequency in Hz, phase in radians.
    """

    amplitude: np.ndarray
    frequency_hz: np.ndarray
    phase: np.ndarray

    @staticmethod
    def zeros(dims: int) -> Sinusoids:
        z = np.zeros((2, 1, dims))
        return Sinusoids(z, z.copy(), z.copy())

    @staticmethod
    def random(
        rng: np.random.Generator,
        dims: int,
        amplitude: float | np.ndarray,
        freq_range: tuple[float, float],
        terms: int = 3,
    ) -> Sinusoids:
        """Smooth random curves whose peak magnitude is bounded by ``amplitude`` (per hand and dim)."""
        weights = rng.uniform(0.3, 1.0, size=(2, terms, dims))
        weights /= weights.sum(axis=1, keepdims=True)
        amp = (
            weights * np.broadcast_to(np.asarray(amplitude, dtype=np.float64), (2, 1, dims))
            if np.ndim(amplitude)
            else weights * float(amplitude)
        )
        freq = rng.uniform(*freq_range, size=(2, terms, dims))
        phase = rng.uniform(0.0, 2 * np.pi, size=(2, terms, dims))
        return Sinusoids(amp, freq, phase)

    def __add__(self, other: Sinusoids) -> Sinusoids:
        return Sinusoids(
            np.concatenate([self.amplitude, other.amplitude], axis=1),
            np.concatenate([self.frequency_hz, other.frequency_hz], axis=1),
            np.concatenate([self.phase, other.phase], axis=1),
        )

    @property
    def bound(self) -> np.ndarray:
        """``(2, D)`` upper bound of ``|value(t)|``."""
        return np.abs(self.amplitude).sum(axis=1)

    def __call__(self, t_s: np.ndarray) -> np.ndarray:
        """Values ``(T, 2, D)`` at times ``(T,)`` seconds."""
        arg = (2 * np.pi) * self.frequency_hz[None] * t_s[:, None, None, None] + self.phase[None]
        return np.einsum("thkd,hkd->thd", np.sin(arg), self.amplitude)


def _single(
    dims: int, dim: int, amplitude: Sequence[float], frequency_hz: float, phase: Sequence[float]
) -> Sinusoids:
    """One sinusoid on component ``dim`` with per-hand amplitude and phase."""
    amp = np.zeros((2, 1, dims))
    freq = np.zeros((2, 1, dims))
    ph = np.zeros((2, 1, dims))
    amp[:, 0, dim] = amplitude
    freq[:, 0, dim] = frequency_hz
    ph[:, 0, dim] = phase
    return Sinusoids(amp, freq, ph)


@dataclass(frozen=True, eq=False)
class ActionSpec:
    """Nominal two-hand motion (camera frame) before the separation offset. Hands ordered [left, right]."""

    frame0: np.ndarray  # (2,3,3) hand frame → camera at rest, columns (f, n, s)
    rotation: Sinusoids  # local axis-angle in the hand frame (D=3), radians
    position0: np.ndarray  # (2,3) wrist position, metres
    position: Sinusoids  # wrist offset (D=3), metres
    pca0: np.ndarray  # (2,A) PCA base coefficients
    pca: Sinusoids  # PCA offsets (D=A)

    def evaluate(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Times ``(T,)`` s → hand frames ``(T,2,3,3)``, wrist positions ``(T,2,3)``, PCA ``(T,2,A)``."""
        local = rotvec_to_matrix(self.rotation(t_s))
        frames = self.frame0[None] @ local
        return frames, self.position0[None] + self.position(t_s), self.pca0[None] + self.pca(t_s)


@dataclass(frozen=True, eq=False)
class HandGeometry:
    """Per-side facts measured on the hand model at one shape (hands ordered [left, right]).

    Attributes:
        canon: ``(2,3,3)`` hand frame in model coordinates, columns ``(f, n, s)``.
        j0: ``(2,3)`` wrist joint of the shaped template (MANO's rotation pivot), metres.
        hand_length: wrist → middle fingertip at the mean pose, metres (mean of both hands).
    """

    canon: np.ndarray
    j0: np.ndarray
    hand_length: float


def default_hand_models(num_pca_comps: int = 6) -> tuple[Any, Any]:
    """``(left, right)`` models with ``flat_hand_mean=False`` (the cached
    :func:`~ev2hands.synth.dataset.pipeline.load_hand_models`, so actions, InterHand loading and rendering
    share one pair per ``num_pca_comps``)."""
    from ev2hands.synth.dataset.pipeline import load_hand_models

    return load_hand_models(int(num_pca_comps), False)


def _normalize(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


_GEOMETRY_CACHE: dict[tuple[int, int, bytes], tuple[Any, Any, HandGeometry]] = {}


def hand_geometry(models: Sequence[Any], betas: np.ndarray) -> HandGeometry:
    """Measure the hand frame, wrist pivot and hand length of both models at shape ``betas (10,)``.

    Remembered per (models, betas) (a subject's clips share one measurement; at most 4,096 kept)."""
    betas = np.asarray(betas, dtype=np.float64)
    key = (id(models[0]), id(models[1]), betas.tobytes())
    cached = _GEOMETRY_CACHE.get(key)
    if cached is None or cached[0] is not models[0] or cached[1] is not models[1]:  # ids can be reused
        if len(_GEOMETRY_CACHE) >= 4096:
            _GEOMETRY_CACHE.clear()
        cached = _GEOMETRY_CACHE[key] = (models[0], models[1], _measure_geometry(models, betas))
    return cached[2]


def _measure_geometry(models: Sequence[Any], betas: np.ndarray) -> HandGeometry:
    num_pca = int(models[0].num_pca_comps) if hasattr(models[0], "num_pca_comps") else 6
    zeros3 = np.zeros((1, 2, 3))
    _, joints = hand_meshes(
        models, zeros3, np.zeros((1, 2, num_pca)), np.broadcast_to(betas, (1, 2, 10)).copy(), zeros3
    )
    joints = joints[
        0
    ]  # (2,21,3) OpenPose order: 0 wrist, 5 index MCP, 9 middle MCP, 12 middle tip, 17 pinky MCP
    wrist = joints[:, 0]
    f = _normalize(joints[:, 9] - wrist)
    thumb_side = joints[:, 5] - joints[:, 17]
    thumb_side = _normalize(thumb_side - np.sum(thumb_side * f, axis=-1, keepdims=True) * f)
    # Right hand: thumb = f × n  ⇒  n = thumb × f; left (mirror): thumb = n × f  ⇒  n = f × thumb.
    n = np.stack([np.cross(f[_LEFT], thumb_side[_LEFT]), np.cross(thumb_side[_RIGHT], f[_RIGHT])])
    s = np.cross(f, n)
    canon = np.stack([f, n, s], axis=-1)
    length = float(np.mean(np.linalg.norm(joints[:, 12] - wrist, axis=-1)))
    return HandGeometry(canon=canon, j0=wrist, hand_length=length)


def _frame(fingers: Sequence[float], palm_normal: Sequence[float]) -> np.ndarray:
    """Hand frame in camera coordinates (columns f, n, s) from approximate finger / palm directions."""
    f = _normalize(np.asarray(fingers, dtype=np.float64))
    n = np.asarray(palm_normal, dtype=np.float64)
    n = _normalize(n - np.dot(n, f) * f)
    return np.stack([f, n, np.cross(f, n)], axis=-1)


def _tilt_x(angle: float) -> np.ndarray:
    """Rotation about camera x by ``angle`` (positive tips upward (−y) fingers toward the camera)."""
    return rotvec_to_matrix(np.array([-angle, 0.0, 0.0]))


class _Params:
    """Explicit action parameters, falling back to seeded draws from documented ranges."""

    def __init__(self, given: dict[str, Any], rng: np.random.Generator, action: str) -> None:
        self.given = dict(given)
        self.rng = rng
        self.action = action
        self.used: set[str] = set()

    def __call__(self, name: str, low: float, high: float | None = None) -> float:
        self.used.add(name)
        draw = float(self.rng.uniform(low, high)) if high is not None else float(low)
        if name in self.given:
            value = self.given[name]
            try:
                value = float(value)
            except (TypeError, ValueError) as exc:
                raise ValueError(
                    f"{self.action}: parameter {name!r} must be a number, got {value!r}"
                ) from exc
            if not np.isfinite(value):
                raise ValueError(f"{self.action}: parameter {name!r} must be finite, got {value}")
            return value
        return draw

    def check_unused(self) -> None:
        unknown = sorted(set(self.given) - self.used)
        if unknown:
            raise ValueError(f"{self.action}: unknown parameter(s) {unknown}; accepted: {sorted(self.used)}")


@dataclass(frozen=True)
class _Layout:
    """Where the hands go and how they are kept apart."""

    spec: ActionSpec
    axis: np.ndarray | None  # separation axis (camera frame); None = no separation (intersection)
    first: int  # hand on the negative side of the axis
    target_gap: float  # gap (m) the closest approach is set to (or at least, if push_only)
    push_only: bool


def _placement(
    p: _Params, geometry: HandGeometry, distance_range: tuple[float, float] = (0.55, 0.65)
) -> tuple[float, float, float]:
    """``(distance, lateral, height)`` of the hands in metres (drawn in this order)."""
    distance = p("distance", *distance_range)
    if distance <= 0.15:
        raise ValueError(f"{p.action}: parameter 'distance' must be > 0.15 m, got {distance}")
    lateral = p("lateral", -0.02, 0.02)
    height = p("height", 0.45 * geometry.hand_length)
    return distance, lateral, height


def _common(p: _Params, geometry: HandGeometry) -> tuple[float, float, float, float]:
    distance, lateral, height = _placement(p, geometry)
    spacing = p("spacing", 0.17, 0.2)
    return distance, lateral, height, spacing


def _side_by_side(
    p: _Params, geometry: HandGeometry, palm_normal_z: float, tilt: float
) -> tuple[np.ndarray, np.ndarray]:
    distance, lateral, height, spacing = _common(p, geometry)
    frame = _tilt_x(tilt) @ _frame([0.0, -1.0, 0.0], [0.0, 0.0, palm_normal_z])
    frames = np.stack([frame, frame])
    positions = np.array(
        [[lateral + spacing / 2, height, distance], [lateral - spacing / 2, height, distance]]
    )
    return frames, positions


def _sway(p: _Params, rng: np.random.Generator, amplitude: float) -> Sinusoids:
    """Small random wrist drift (metres), slow."""
    return Sinusoids.random(rng, 3, p("sway", amplitude), (0.1, 0.5))


def _static_fingers(p: _Params, rng: np.random.Generator, dims: int) -> tuple[np.ndarray, Sinusoids]:
    base = rng.uniform(-0.3, 0.3, size=(2, dims))
    return base, Sinusoids.random(rng, dims, p("finger_motion", 0.2), (0.2, 0.8))


def _build_wave(
    p: _Params, rng: np.random.Generator, geometry: HandGeometry, dims: int, palm_normal_z: float
) -> _Layout:
    frames, positions = _side_by_side(p, geometry, palm_normal_z, p("tilt", -0.1, 0.2))
    freq = p("frequency", 1.0, 2.0)
    amp = np.deg2rad(p("amplitude_deg", 15.0, 25.0))
    phase0 = rng.uniform(0, 2 * np.pi)
    lag = p("phase_lag", 0.0, 0.6)
    # Side-to-side wave = rotation about the palm normal (hand frame axis 1).
    rotation = _single(3, 1, [amp, amp], freq, [phase0, phase0 + lag])
    rotation = rotation + _single(3, 2, [0.25 * amp, 0.25 * amp], freq, [phase0 + 0.5, phase0 + lag + 0.5])
    pca0, pca = _static_fingers(p, rng, dims)
    spec = ActionSpec(frames, rotation, positions, _sway(p, rng, 0.01), pca0, pca)
    return _Layout(spec, np.array([1.0, 0.0, 0.0]), _RIGHT, p("margin", 0.005), True)


def _palm_wave(p: _Params, rng: np.random.Generator, geometry: HandGeometry, dims: int) -> _Layout:
    return _build_wave(p, rng, geometry, dims, palm_normal_z=-1.0)


def _dorsal_wave(p: _Params, rng: np.random.Generator, geometry: HandGeometry, dims: int) -> _Layout:
    return _build_wave(p, rng, geometry, dims, palm_normal_z=1.0)


def _wrist_rotation(p: _Params, rng: np.random.Generator, geometry: HandGeometry, dims: int) -> _Layout:
    frames, positions = _side_by_side(p, geometry, -1.0, p("tilt", -0.1, 0.2))
    freq = p("frequency", 0.5, 1.2)
    amp = np.deg2rad(p("amplitude_deg", 60.0, 85.0))
    phase0 = rng.uniform(0, 2 * np.pi)
    # Pronation/supination = rotation about the forearm/finger axis (hand frame axis 0); mirrored per side.
    rotation = _single(3, 0, [amp, -amp], freq, [phase0, phase0 + p("phase_lag", 0.0, 0.4)])
    pca0, pca = _static_fingers(p, rng, dims)
    spec = ActionSpec(frames, rotation, positions, _sway(p, rng, 0.01), pca0, pca)
    return _Layout(spec, np.array([1.0, 0.0, 0.0]), _RIGHT, p("margin", 0.005), True)


def _articulation(p: _Params, rng: np.random.Generator, geometry: HandGeometry, dims: int) -> _Layout:
    frames, positions = _side_by_side(p, geometry, -1.0, p("tilt", -0.1, 0.2))
    freq = p("frequency", 0.6, 1.5)
    amp = p("amplitude", 1.2, 1.8)
    if not 0 <= amp <= PCA_LIMIT:
        raise ValueError(f"articulation: parameter 'amplitude' must lie in [0, {PCA_LIMIT}], got {amp}")
    # Component 0 (largest variance) opens/closes the hand; the others get smaller random motion.
    weights = np.concatenate([[1.0], np.full(dims - 1, 0.5)])[:dims]
    pca = Sinusoids.random(rng, dims, amp * weights, (0.6 * freq, 1.4 * freq), terms=2)
    rotation = Sinusoids.random(rng, 3, 0.08, (0.2, 0.6))
    spec = ActionSpec(frames, rotation, positions, _sway(p, rng, 0.01), np.zeros((2, dims)), pca)
    return _Layout(spec, np.array([1.0, 0.0, 0.0]), _RIGHT, p("margin", 0.005), True)


def _facing(
    p: _Params, geometry: HandGeometry, spacing_default: tuple[float, float]
) -> tuple[np.ndarray, np.ndarray, float]:
    distance, lateral, height = _placement(p, geometry)
    tilt = p("tilt", 0.2, 0.5)
    # Palms face each other: the right hand (image left) looks along +x, the left hand along −x.
    frames = np.stack(
        [_tilt_x(tilt) @ _frame([0, -1, 0], [-1, 0, 0]), _tilt_x(tilt) @ _frame([0, -1, 0], [1, 0, 0])]
    )
    positions = np.array([[lateral + 0.04, height, distance], [lateral - 0.04, height, distance]])
    return frames, positions, p("travel", *spacing_default)


def _clap(p: _Params, rng: np.random.Generator, geometry: HandGeometry, dims: int) -> _Layout:
    frames, positions, travel = _facing(p, geometry, (0.06, 0.12))
    freq = p("frequency", 1.2, 2.5)
    # Each hand moves travel/2 outward and back: 1 − cos profile, closest approach at phase 0.
    position = _single(3, 0, [travel / 4, -travel / 4], freq, [-np.pi / 2, -np.pi / 2])
    position0 = positions + np.array([[travel / 4, 0, 0], [-travel / 4, 0, 0]])
    pca0 = np.zeros((2, dims))
    spec = ActionSpec(
        frames,
        Sinusoids.random(rng, 3, 0.05, (0.2, 0.5)),
        position0,
        position,
        pca0,
        Sinusoids.random(rng, dims, 0.1, (0.2, 0.6)),
    )
    return _Layout(spec, np.array([1.0, 0.0, 0.0]), _RIGHT, p("contact_gap", 0.004), False)


def _intersection(p: _Params, rng: np.random.Generator, geometry: HandGeometry, dims: int) -> _Layout:
    frames, positions, travel = _facing(p, geometry, (0.04, 0.08))
    freq = p("frequency", 0.4, 0.9)
    penetration = p("penetration", 0.02, 0.04)
    if penetration <= 0:
        raise ValueError(f"intersection: parameter 'penetration' must be > 0 m, got {penetration}")
    offset_y = p("vertical_offset", 0.008, 0.015)
    position = _single(3, 0, [travel / 4, -travel / 4], freq, [-np.pi / 2, -np.pi / 2])
    position = position + _single(3, 1, [0.01, -0.01], 0.5 * freq, [0.0, 0.0])
    position0 = positions + np.array([[travel / 4, offset_y / 2, 0], [-travel / 4, -offset_y / 2, 0]])
    spec = ActionSpec(
        frames,
        Sinusoids.random(rng, 3, 0.05, (0.2, 0.5)),
        position0,
        position,
        np.zeros((2, dims)),
        Sinusoids.random(rng, dims, 0.3, (0.2, 0.6)),
    )
    return _Layout(spec, np.array([1.0, 0.0, 0.0]), _RIGHT, -penetration, False)


def _occlusion(p: _Params, rng: np.random.Generator, geometry: HandGeometry, dims: int) -> _Layout:
    distance, lateral, height = _placement(p, geometry, (0.5, 0.6))
    front = int(p("front_right", float(rng.integers(0, 2))) > 0.5)  # 1: right hand in front, 0: left
    back = 1 - front
    depth = p("depth_gap", 0.06, 0.09)
    sweep = p("sweep", 0.07, 0.1)
    freq = p("frequency", 0.3, 0.7)
    frame = _tilt_x(p("tilt", -0.1, 0.2)) @ _frame([0, -1, 0], [0, 0, -1])
    frames = np.stack([frame, frame])
    positions = np.zeros((2, 3))
    positions[front] = [lateral, height, distance]
    positions[back] = [lateral, height - 0.01, distance + depth]
    position = _single(3, 0, [sweep, sweep], freq, [0.0, 0.0])
    position.amplitude[back] = 0.0
    position = position + _single(3, 1, [0.01, 0.01], 0.5 * freq, [0.0, 1.0])
    pca0, pca = _static_fingers(p, rng, dims)
    spec = ActionSpec(frames, Sinusoids.random(rng, 3, 0.1, (0.2, 0.6)), positions, position, pca0, pca)
    return _Layout(spec, np.array([0.0, 0.0, 1.0]), front, p("margin", 0.005), True)


def _free_style(p: _Params, rng: np.random.Generator, geometry: HandGeometry, dims: int) -> _Layout:
    frames, positions = _side_by_side(p, geometry, -1.0, 0.0)
    tilt_amp = p("orientation_spread", 0.6)
    base = rotvec_to_matrix(rng.uniform(-1, 1, size=(2, 3)) * tilt_amp / np.sqrt(3))
    frames = frames @ base
    speed = p("speed", 0.5, 1.0)
    rotation = Sinusoids.random(rng, 3, p("rotation_amplitude", 0.6), (0.15 * speed, 1.0 * speed), terms=3)
    position = Sinusoids.random(rng, 3, np.array([0.04, 0.03, 0.05]), (0.1 * speed, 0.6 * speed), terms=3)
    pca_amp = p("finger_amplitude", 1.5)
    if not 0 <= pca_amp <= PCA_LIMIT:
        raise ValueError(
            f"free_style: parameter 'finger_amplitude' must lie in [0, {PCA_LIMIT}], got {pca_amp}"
        )
    pca = Sinusoids.random(rng, dims, pca_amp, (0.2 * speed, 1.2 * speed), terms=3)
    spec = ActionSpec(frames, rotation, positions, position, np.zeros((2, dims)), pca)
    return _Layout(spec, np.array([1.0, 0.0, 0.0]), _RIGHT, p("margin", 0.005), True)


_BUILDERS: dict[str, Callable[[_Params, np.random.Generator, HandGeometry, int], _Layout]] = {
    "palm_wave": _palm_wave,
    "dorsal_wave": _dorsal_wave,
    "wrist_rotation": _wrist_rotation,
    "articulation": _articulation,
    "clap": _clap,
    "intersection": _intersection,
    "occlusion": _occlusion,
    "free_style": _free_style,
}
assert tuple(_BUILDERS) == ACTIONS


class ProceduralMotion(MotionSequence):
    """A procedural action: the analytic :class:`ActionSpec` plus the calibrated separation offset."""

    def __init__(
        self,
        *,
        action: str,
        subject_id: int,
        num_pca_comps: int,
        duration_s: float,
        spec: ActionSpec,
        geometry: HandGeometry,
        betas: np.ndarray,
        offset: np.ndarray,
        time_scale: float = 1.0,
        params: dict[str, Any] | None = None,
    ) -> None:
        super().__init__(
            action=action,
            subject_id=subject_id,
            num_pca_comps=num_pca_comps,
            native_duration_s=duration_s,
            time_scale=time_scale,
        )
        self.spec = spec
        self.geometry = geometry
        self.betas = np.asarray(betas, dtype=np.float64)
        self.offset = np.asarray(offset, dtype=np.float64)
        self.params = dict(params or {})
        count = max(2, int(np.ceil(duration_s * _REFERENCE_RATE_HZ)) + 1)
        self._reference_t = np.linspace(0.0, duration_s, count)
        self._reference_rotvec = unwrap_rotvec(matrix_to_rotvec(self._root_matrices(self._reference_t)))

    def _root_matrices(self, t_s: np.ndarray) -> np.ndarray:
        frames, _, _ = self.spec.evaluate(t_s)
        return frames @ np.swapaxes(self.geometry.canon, -1, -2)[None]

    def _evaluate(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        frames, wrist, pca = self.spec.evaluate(t_s)
        roots = frames @ np.swapaxes(self.geometry.canon, -1, -2)[None]
        reference = np.empty((len(t_s), 2, 3))
        for hand in range(2):
            for axis in range(3):
                reference[:, hand, axis] = np.interp(
                    t_s, self._reference_t, self._reference_rotvec[:, hand, axis]
                )
        global_orient = continuous_rotvec(matrix_to_rotvec(roots), reference)
        hand_pose = np.zeros((len(t_s), 2, self.num_pca_comps))
        animated = min(self.num_pca_comps, pca.shape[-1])
        hand_pose[..., :animated] = pca[..., :animated]
        transl = wrist + self.offset[None] - self.geometry.j0[None]
        betas = np.broadcast_to(self.betas, (len(t_s), 2, 10)).copy()
        return global_orient, hand_pose, betas, transl, np.ones((len(t_s), 2), dtype=bool)


def _calibration_vertices(models: Sequence[Any], motion: ProceduralMotion) -> np.ndarray:
    """Vertices ``(G,2,V,3)`` on the calibration grid (``_CALIBRATION_RATE_HZ``)."""
    duration = motion.native_duration_s
    count = max(2, int(np.ceil(duration * _CALIBRATION_RATE_HZ)) + 1)
    global_orient, hand_pose, betas, transl, _ = motion._evaluate(np.linspace(0.0, duration, count))
    return hand_meshes(models, global_orient, hand_pose, betas, transl)[0]


def _depth_to_fit(vertices: np.ndarray, margin_px: float = 4.0) -> float:
    """Smallest push along +z (m) that brings every vertex inside the DAVIS346 image (``margin_px`` inset)."""
    width, height = DAVIS346_SIZE
    fx, fy, cx, cy = DAVIS346_K[0, 0], DAVIS346_K[1, 1], DAVIS346_K[0, 2], DAVIS346_K[1, 2]
    x, y, z = vertices[..., 0].ravel(), vertices[..., 1].ravel(), vertices[..., 2].ravel()
    # Inside iff  −(c − m)/f ≤ x/z ≤ (W − c − m)/f  (same for y); solve each bound for z.
    need_x = np.where(x > 0, x * fx / (width - cx - margin_px), -x * fx / (cx - margin_px))
    need_y = np.where(y > 0, y * fy / (height - cy - margin_px), -y * fy / (cy - margin_px))
    return float(max(0.0, np.max(np.maximum(need_x, need_y) - z)))


def _separation_gaps(vertices: np.ndarray, axis: np.ndarray, first: int) -> np.ndarray:
    """Per calibration time: min over the second hand of ``axis·v`` minus max over the first hand."""
    along = vertices @ axis
    return along[:, 1 - first].min(axis=-1) - along[:, first].max(axis=-1)


def _reposed(
    layout: _Layout, name: str, prior: Mapping[str, Any], geometry: HandGeometry, key: tuple[int, ...]
) -> _Layout:
    """``layout`` with its spec re-posed by the pose prior (seeded by ``SeedSequence(key)``)."""
    from ev2hands.synth.motion.prior import repose

    rng = np.random.default_rng(np.random.SeedSequence(key))
    dims = layout.spec.pca0.shape[-1]

    def other_key_pose(r: np.random.Generator) -> np.ndarray:
        others = [a for a in ACTIONS if a != name]
        other = others[int(r.integers(len(others)))]
        spec = _BUILDERS[other](_Params({}, r, other), r, geometry, dims).spec
        return spec.pca0 + spec.pca(np.array([r.uniform(0.0, 10.0)]))[0]

    return replace(layout, spec=repose(layout.spec, rng, prior, other_key_pose))


def make_action(
    name: str,
    duration_s: float,
    subject: Subject | None = None,
    seed: int = 0,
    *,
    models: Sequence[Any] | None = None,
    num_pca_comps: int = 6,
    time_scale: float = 1.0,
    keep_in_view: bool = True,
    prior: Mapping[str, Any] | None = None,
    **params: Any,
) -> ProceduralMotion:
    """Build one of :data:`ACTIONS` as a real-time :class:`MotionSequence` of ``duration_s`` seconds.

    ``subject`` gives the shared hand shape (``None`` → mean shape, id −1); ``seed`` draws every parameter
    not given in ``params`` from its documented range (see ``docs/motion.md``); ``models`` are the
    ``(left, right)`` hand models (default: :func:`default_hand_models`). Common parameters: ``distance``
    (m, wrist depth), ``lateral`` (m), ``height`` (m, wrist y), ``spacing`` (m between wrists),
    ``frequency`` (Hz), ``margin`` (m, minimum gap between the hands). ``keep_in_view`` pushes both hands
    back along the optical axis (constant offset) until every vertex projects inside the DAVIS346 image.
    ``prior`` (a mapping of :data:`~ev2hands.synth.motion.prior.PRIOR_KEYS`, may be empty) re-poses the
    action by the continuous pose prior of :mod:`ev2hands.synth.motion.prior` before the calibration, from
    its own random stream (the action's parameter draws are unchanged).
    """
    if name not in ACTIONS:
        raise ValueError(f"action: unknown name {name!r}; valid actions: {', '.join(ACTIONS)}")
    try:
        duration_s = float(duration_s)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"duration_s: expected a number of seconds, got {duration_s!r}") from exc
    if not np.isfinite(duration_s) or duration_s <= 0:
        raise ValueError(f"duration_s: expected a finite positive number of seconds, got {duration_s}")
    if models is None:
        models = default_hand_models(int(num_pca_comps))
    betas = np.zeros(10) if subject is None else np.asarray(subject.betas, dtype=np.float64)
    if betas.shape != (10,) or not np.all(np.isfinite(betas)):
        raise ValueError(f"subject.betas: expected 10 finite shape coefficients, got {betas}")
    subject_id = -1 if subject is None else int(subject.id)
    rng = np.random.default_rng(np.random.SeedSequence((int(seed), ACTIONS.index(name), subject_id + 1)))
    geometry = hand_geometry(models, betas)
    p = _Params(params, rng, name)
    layout = _BUILDERS[name](p, rng, geometry, min(int(num_pca_comps), NUM_ANIMATED_PCA))
    p.check_unused()
    if prior is not None:
        layout = _reposed(layout, name, prior, geometry, (int(seed), ACTIONS.index(name), subject_id + 1, 1))
    pca_bound = np.abs(layout.spec.pca0) + layout.spec.pca.bound
    if np.any(pca_bound > PCA_LIMIT + 1e-9):
        raise ValueError(
            f"{name}: PCA coefficients could reach {pca_bound.max():.2f} > PCA_LIMIT={PCA_LIMIT}"
        )
    kwargs = dict(
        action=name,
        subject_id=subject_id,
        num_pca_comps=int(num_pca_comps),
        duration_s=duration_s,
        spec=layout.spec,
        geometry=geometry,
        betas=betas,
        time_scale=time_scale,
        params=params,
    )
    motion = ProceduralMotion(offset=np.zeros((2, 3)), **kwargs)
    offset = np.zeros((2, 3))
    if layout.axis is not None:
        axis = layout.axis / np.linalg.norm(layout.axis)
        gaps = _separation_gaps(_calibration_vertices(models, motion), axis, layout.first)
        shift = layout.target_gap - gaps.min()
        if layout.push_only:
            shift = max(shift, 0.0)
        offset[layout.first] = -0.5 * shift * axis
        offset[1 - layout.first] = 0.5 * shift * axis
        motion = ProceduralMotion(offset=offset, **kwargs)
    if keep_in_view:
        push = _depth_to_fit(_calibration_vertices(models, motion))
        if push > 0:
            offset = offset + np.array([0.0, 0.0, push])
            motion = ProceduralMotion(offset=offset, **kwargs)
    return motion
