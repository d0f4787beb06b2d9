"""Two-hand motion sequences evaluated at arbitrary int64 µs timestamps.

A :class:`MotionSequence` is a function of time returning MANO-format parameters for both hands, ordered
[left, right], in the OpenCV camera frame (x right, y down, z forward, metres). Concrete sequences are the
procedural actions (:mod:`ev2hands.synth.motion.actions`) and InterHand2.6M captures
(:mod:`ev2hands.synth.motion.interhand`).
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = [
    "HandMotion",
    "MotionSequence",
    "continuous_rotvec",
    "matrix_to_rotvec",
    "rotvec_to_matrix",
    "unwrap_rotvec",
]

NUM_BETAS = 10
HAND_SIDES = ("left", "right")


def rotvec_to_matrix(rotvec: np.ndarray) -> np.ndarray:
    """Rodrigues: axis-angle ``(..., 3)`` radians → rotation matrices ``(..., 3, 3)`` (vectorised)."""
    rotvec = np.asarray(rotvec, dtype=np.float64)
    angle = np.linalg.norm(rotvec, axis=-1, keepdims=True)
    small = angle < 1e-12
    axis = rotvec / np.where(small, 1.0, angle)
    x, y, z = axis[..., 0], axis[..., 1], axis[..., 2]
    zeros = np.zeros_like(x)
    skew = np.stack([zeros, -z, y, z, zeros, -x, -y, x, zeros], axis=-1).reshape((*rotvec.shape[:-1], 3, 3))
    sin = np.sin(angle)[..., None]
    cos = np.cos(angle)[..., None]
    eye = np.broadcast_to(np.eye(3), skew.shape)
    return eye + sin * skew + (1.0 - cos) * (skew @ skew)


def matrix_to_rotvec(matrix: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` → principal axis-angle ``(..., 3)`` (angle in [0, π])."""
    matrix = np.asarray(matrix, dtype=np.float64)
    flat = matrix.reshape(-1, 3, 3)
    return Rotation.from_matrix(flat).as_rotvec().reshape((*matrix.shape[:-2], 3))


def continuous_rotvec(rotvec: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Pick, per element, the axis-angle equivalent to ``rotvec`` that is closest to ``reference``.

    The equivalents of ``θ·u`` are ``(θ + 2πk)·u`` for integer ``k`` (negative ``k`` flips the axis); all
    give the same rotation. Shapes ``(..., 3)``.
    """
    rotvec = np.asarray(rotvec, dtype=np.float64)
    reference = np.asarray(reference, dtype=np.float64)
    angle = np.linalg.norm(rotvec, axis=-1, keepdims=True)
    safe = np.where(angle < 1e-12, 1.0, angle)
    axis = np.where(
        angle < 1e-12,
        reference / np.maximum(np.linalg.norm(reference, axis=-1, keepdims=True), 1e-12),
        rotvec / safe,
    )
    # Best continuous angle along the axis: closest to the reference's projection on it.
    target = np.sum(reference * axis, axis=-1, keepdims=True)
    k = np.round((target - angle) / (2.0 * np.pi))
    return axis * (angle + 2.0 * np.pi * k)


def unwrap_rotvec(rotvec: np.ndarray, axis: int = 0) -> np.ndarray:
    """Make a time series of axis-angles ``(T, ..., 3)`` continuous along ``axis`` (sequential unwrap)."""
    series = np.moveaxis(np.asarray(rotvec, dtype=np.float64), axis, 0).copy()
    for i in range(1, series.shape[0]):
        series[i] = continuous_rotvec(series[i], series[i - 1])
    return np.moveaxis(series, 0, axis)


@dataclass(frozen=True, eq=False)
class HandMotion:
    """Both hands' MANO parameters at ``T`` timestamps, camera frame, hands ordered [left, right].

    Attributes:
        t_us: ``(T,)`` int64 timestamps, microseconds.
        global_orient: ``(T, 2, 3)`` root axis-angle (radians) in the camera frame.
        hand_pose: ``(T, 2, P)`` PCA coefficients (``flat_hand_mean=False``: 0 = MANO mean pose).
        betas: ``(T, 2, 10)`` shape coefficients.
        transl: ``(T, 2, 3)`` MANO translation (metres, camera frame; the wrist is at ``J0(betas) + transl``).
        present: ``(T, 2)`` bool; parameters of absent hands are zeros.
    """

    t_us: np.ndarray
    global_orient: np.ndarray
    hand_pose: np.ndarray
    betas: np.ndarray
    transl: np.ndarray
    present: np.ndarray

    def __post_init__(self) -> None:
        num = len(self.t_us)
        expected = {"global_orient": 3, "betas": NUM_BETAS, "transl": 3}
        for name, width in expected.items():
            arr = getattr(self, name)
            if arr.shape != (num, 2, width):
                raise ValueError(f"HandMotion.{name}: expected shape {(num, 2, width)}, got {arr.shape}")
        if self.hand_pose.ndim != 3 or self.hand_pose.shape[:2] != (num, 2):
            raise ValueError(
                f"HandMotion.hand_pose: expected shape ({num}, 2, P), got {self.hand_pose.shape}"
            )
        if self.present.shape != (num, 2) or self.present.dtype != np.bool_:
            raise ValueError(
                f"HandMotion.present: expected bool shape {(num, 2)}, got "
                f"{self.present.dtype} {self.present.shape}"
            )

    def __len__(self) -> int:
        return len(self.t_us)

    @property
    def num_pca_comps(self) -> int:
        return int(self.hand_pose.shape[-1])

    def hand(self, side: int | str) -> dict[str, np.ndarray]:
        """Parameters of one hand (0/'left' or 1/'right') as a dict of ``(T, ·)`` arrays."""
        index = HAND_SIDES.index(side) if isinstance(side, str) else int(side)
        return {
            "global_orient": self.global_orient[:, index],
            "hand_pose": self.hand_pose[:, index],
            "betas": self.betas[:, index],
            "transl": self.transl[:, index],
        }

    def to_meshes(self, models: Sequence[Any], absent_value: float = np.nan) -> tuple[np.ndarray, np.ndarray]:
        """Vertices ``(T, 2, V, 3)`` and joints ``(T, 2, 21, 3)`` (float64, metres) through the hand model.

        ``models``: ``(left_model, right_model)`` from ``ev2hands.hands.load_hand_model`` (with this motion's
        ``num_pca_comps``). Absent hands are filled with ``absent_value``.
        """
        return hand_meshes(
            models,
            self.global_orient,
            self.hand_pose,
            self.betas,
            self.transl,
            self.present,
            absent_value=absent_value,
        )


def model_dtype(model: Any) -> Any:
    """Floating dtype of a hand model's buffers (``torch.float32`` if it has none)."""
    import torch

    for buffer in model.buffers():
        if buffer.is_floating_point():
            return buffer.dtype
    return torch.float32


def hand_meshes(
    models: Sequence[Any],
    global_orient: np.ndarray,
    hand_pose: np.ndarray,
    betas: np.ndarray,
    transl: np.ndarray,
    present: np.ndarray | None = None,
    absent_value: float = np.nan,
) -> tuple[np.ndarray, np.ndarray]:
    """Both hand models on ``(T, 2, ·)`` parameters → vertices ``(T,2,V,3)``, joints ``(T,2,21,3)``."""
    import torch

    if len(models) != 2:
        raise ValueError(f"models: expected (left_model, right_model), got {len(models)} models")
    verts_out, joints_out = [], []
    for side, model in enumerate(models):
        dtype = model_dtype(model)
        with torch.no_grad():
            output = model(
                global_orient=torch.as_tensor(global_orient[:, side], dtype=dtype),
                hand_pose=torch.as_tensor(hand_pose[:, side], dtype=dtype),
                betas=torch.as_tensor(betas[:, side], dtype=dtype),
                transl=torch.as_tensor(transl[:, side], dtype=dtype),
            )
        verts_out.append(output.vertices.double().numpy())
        joints_out.append(output.joints.double().numpy())
    vertices = np.stack(verts_out, axis=1)
    joints = np.stack(joints_out, axis=1)
    if present is not None:
        vertices[~present] = absent_value
        joints[~present] = absent_value
    return vertices, joints


class MotionSequence:
    """A two-hand motion, evaluated with :meth:`sample` at int64 µs timestamps in ``[0, duration_us]``.

    Subclasses implement :meth:`_evaluate` at motion times in seconds (real time of the performed motion).
    ``time_scale`` maps motion time to stamped time: ``t_stamped = t_motion · time_scale``; 1.0 is real
    time, ``1/33.3`` reproduces the official Ev2Hands-S playback (30 fps poses stamped 1 ms apart).
    """

    action: str
    subject_id: int
    num_pca_comps: int
    native_duration_s: float
    time_scale: float

    def __init__(
        self,
        *,
        action: str,
        subject_id: int,
        num_pca_comps: int,
        native_duration_s: float,
        time_scale: float = 1.0,
    ) -> None:
        if not np.isfinite(native_duration_s) or native_duration_s < 0:
            raise ValueError(
                f"duration: expected a finite non-negative number of seconds, got {native_duration_s}"
            )
        if not np.isfinite(time_scale) or time_scale <= 0:
            raise ValueError(f"time_scale: expected a finite positive factor, got {time_scale}")
        if int(num_pca_comps) < 1 or int(num_pca_comps) > 45:
            raise ValueError(f"num_pca_comps: expected 1..45, got {num_pca_comps}")
        self.action = str(action)
        self.subject_id = int(subject_id)
        self.num_pca_comps = int(num_pca_comps)
        self.native_duration_s = float(native_duration_s)
        self.time_scale = float(time_scale)

    @property
    def duration_us(self) -> int:
        """Stamped duration in microseconds (``native_duration_s · time_scale``)."""
        return round(self.native_duration_s * self.time_scale * 1e6)

    def with_time_scale(self, time_scale: float) -> MotionSequence:
        """A copy played back ``time_scale`` times slower (``< 1`` = faster, official ≈ 1/33.3)."""
        if not np.isfinite(time_scale) or time_scale <= 0:
            raise ValueError(f"time_scale: expected a finite positive factor, got {time_scale}")
        other = copy.copy(self)
        other.time_scale = float(time_scale)
        return other

    def timestamps(self, rate_hz: float) -> np.ndarray:
        """Uniform int64 µs grid at ``rate_hz`` covering ``[0, duration_us]``."""
        if not np.isfinite(rate_hz) or rate_hz <= 0:
            raise ValueError(f"rate_hz: expected a positive rate, got {rate_hz}")
        step = 1e6 / rate_hz
        count = int(np.floor(self.duration_us / step + 1e-9)) + 1
        return np.round(np.arange(count) * step).astype(np.int64)

    def sample(self, t_us: np.ndarray | Sequence[int] | int) -> HandMotion:
        """Evaluate both hands at ``t_us`` (``(T,)`` int64 µs, each in ``[0, duration_us]``)."""
        t = np.atleast_1d(np.asarray(t_us))
        if t.ndim != 1:
            raise ValueError(f"t_us: expected a 1-D array of timestamps, got shape {t.shape}")
        if t.dtype.kind not in "iu":
            if t.dtype.kind == "f" and np.all(np.isfinite(t)) and np.all(t == np.round(t)):
                t = t.astype(np.int64)
            else:
                raise ValueError(f"t_us: expected integer microseconds, got dtype {t.dtype}")
        t = t.astype(np.int64)
        if t.size and (t.min() < 0 or t.max() > self.duration_us):
            raise ValueError(
                f"t_us: timestamps must lie in [0, {self.duration_us}] µs "
                f"({self.action}), got range [{t.min()}, {t.max()}]"
            )
        motion_s = t.astype(np.float64) / (1e6 * self.time_scale)
        motion_s = np.minimum(motion_s, self.native_duration_s)
        global_orient, hand_pose, betas, transl, present = self._evaluate(motion_s)
        for name, arr in (
            ("global_orient", global_orient),
            ("hand_pose", hand_pose),
            ("betas", betas),
            ("transl", transl),
        ):
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"{self.action} (subject {self.subject_id}): non-finite {name} produced")
        return HandMotion(
            t_us=t,
            global_orient=global_orient,
            hand_pose=hand_pose,
            betas=betas,
            transl=transl,
            present=present,
        )

    def _evaluate(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Motion times ``(T,)`` s → ``global_orient, hand_pose, betas, transl, present`` (T,2,·)."""
        raise NotImplementedError

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(action={self.action!r}, subject_id={self.subject_id}, "
            f"duration_us={self.duration_us}, num_pca_comps={self.num_pca_comps}, "
            f"time_scale={self.time_scale:g})"
        )
