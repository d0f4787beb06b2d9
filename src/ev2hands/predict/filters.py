"""Temporal smoothing of tracked hands: the 1€ filter, a constant-velocity Kalman filter, pose smoothing.

Both filters take one sample at a time, ``f(x, t_s)``: ``x`` a float or an array (filtered element-wise),
``t_s`` its time in **seconds**, strictly increasing. The first sample (and the first sample of an element
after :meth:`reset`) passes through unchanged.

Rotations are never filtered as raw axis-angle (which jumps near π): :class:`PoseSmoother` converts
``global_orient`` to the continuous 6D representation (the first two columns of the rotation matrix,
Zhou et al. 2019), filters those 6 numbers and maps back with Gram–Schmidt.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

__all__ = [
    "ConstantVelocityKalman",
    "OneEuroFilter",
    "PoseSmoother",
    "SmoothingConfig",
    "axis_angle_to_rot6d",
    "rot6d_to_axis_angle",
]

ArrayLike = float | np.ndarray


def _alpha(cutoff_hz: np.ndarray | float, dt_s: float) -> np.ndarray | float:
    """Smoothing factor ``α = 1 / (1 + τ/T_e)`` with ``τ = 1/(2π f_c)`` (Casiez et al. 2012)."""
    tau = 1.0 / (2.0 * math.pi * np.asarray(cutoff_hz, dtype=np.float64))
    return 1.0 / (1.0 + tau / dt_s)


class _SampleFilter:
    """Shared bookkeeping: scalar/array in and out, strictly increasing time, per-element reset."""

    def __init__(self) -> None:
        self._t_prev: float | None = None
        self._shape: tuple[int, ...] | None = None
        self._scalar = False
        self._fresh: np.ndarray | None = None  # elements whose next sample passes through

    def _prepare(self, x: ArrayLike, t_s: float) -> tuple[np.ndarray, float | None]:
        t_s = float(t_s)
        if not math.isfinite(t_s):
            raise ValueError(f"{type(self).__name__}: t_s must be a finite time in seconds, got {t_s!r}")
        arr = np.asarray(x, dtype=np.float64)
        if self._shape is None:
            self._shape = arr.shape
            self._scalar = arr.ndim == 0
            self._fresh = np.ones(arr.shape, bool)
        elif arr.shape != self._shape:
            raise ValueError(
                f"{type(self).__name__}: sample shape {arr.shape} differs from the first sample's "
                f"{self._shape}; use one filter per signal (or reset_all())"
            )
        dt = None
        if self._t_prev is not None:
            dt = t_s - self._t_prev
            if not dt > 0:
                raise ValueError(
                    f"{type(self).__name__}: timestamps must increase strictly, got t_s={t_s} after "
                    f"{self._t_prev} (seconds)"
                )
        self._t_prev = t_s
        return arr, dt

    def _out(self, value: np.ndarray) -> ArrayLike:
        return float(value) if self._scalar else value.copy()

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Forget the state of all elements (``mask=None``) or of those where ``mask`` is True: their next
        sample passes through. The sample shape and the last timestamp are kept."""
        if self._fresh is None:
            return
        if mask is None:
            self._fresh[...] = True
        else:
            self._fresh |= np.broadcast_to(np.asarray(mask, bool), self._fresh.shape)

    def reset_all(self) -> None:
        """Forget everything, including the sample shape and the last timestamp."""
        self.__init__()  # type: ignore[misc]


class OneEuroFilter(_SampleFilter):
    """The 1€ filter (Casiez, Roussel, Vogel, CHI 2012): an adaptive first-order low-pass.

    Per sample: ``dx = (x - x̂_prev)/T_e`` (derivative of the previous *filtered* value, as the reference
    implementation since 08/2023), ``d̂x = α(d_cutoff)·dx + (1-α(d_cutoff))·d̂x_prev``,
    ``f_c = min_cutoff + beta·|d̂x|``, ``x̂ = α(f_c)·x + (1-α(f_c))·x̂_prev`` with ``T_e`` the time since the
    previous sample.

    Args:
        min_cutoff: cutoff at rest, Hz (lower: less jitter, more lag).
        beta: speed coefficient, Hz per (unit of x)/s — it **depends on the units of x**: for joints in
            metres, 1 Hz at rest rising to 20 Hz at 1 m/s is ``beta ≈ 19`` s/m (0.019 for millimetres).
        d_cutoff: cutoff of the derivative, Hz.
        Each may be a float or an array broadcastable to the sample shape (per-element parameters).
    """

    def __init__(self, min_cutoff: ArrayLike = 1.0, beta: ArrayLike = 0.0, d_cutoff: ArrayLike = 1.0) -> None:
        super().__init__()
        for name, value in (("min_cutoff", min_cutoff), ("beta", beta), ("d_cutoff", d_cutoff)):
            arr = np.asarray(value, dtype=np.float64)
            if not np.all(np.isfinite(arr)) or np.any(arr < 0) or (name != "beta" and np.any(arr <= 0)):
                raise ValueError(
                    f"OneEuroFilter: {name} must be {'>= 0' if name == 'beta' else '> 0'} "
                    f"(Hz{' per unit/s' if name == 'beta' else ''}), got {value!r}"
                )
        self.min_cutoff = np.asarray(min_cutoff, dtype=np.float64)
        self.beta = np.asarray(beta, dtype=np.float64)
        self.d_cutoff = np.asarray(d_cutoff, dtype=np.float64)
        self._x_prev: np.ndarray | None = None
        self._dx_prev: np.ndarray | None = None

    def reset_all(self) -> None:
        """Forget everything, including the sample shape and the last timestamp (parameters are kept)."""
        _SampleFilter.__init__(self)
        self._x_prev = self._dx_prev = None

    def __call__(self, x: ArrayLike, t_s: float) -> ArrayLike:
        """Filter one sample ``x`` taken at ``t_s`` seconds; returns the filtered value (same type/shape)."""
        arr, dt = self._prepare(x, t_s)
        assert self._fresh is not None
        if self._x_prev is None or dt is None:
            self._x_prev = arr.copy()
            self._dx_prev = np.zeros_like(arr)
            self._fresh[...] = False
            return self._out(arr)
        assert self._dx_prev is not None
        fresh = self._fresh
        dx = np.where(fresh, 0.0, (arr - self._x_prev) / dt)
        dx_hat = _alpha(self.d_cutoff, dt) * dx + (1.0 - _alpha(self.d_cutoff, dt)) * self._dx_prev
        dx_hat = np.where(fresh, 0.0, dx_hat)
        a = _alpha(self.min_cutoff + self.beta * np.abs(dx_hat), dt)
        x_hat = np.where(fresh, arr, a * arr + (1.0 - a) * self._x_prev)
        self._x_prev, self._dx_prev = x_hat, dx_hat
        fresh[...] = False
        return self._out(x_hat)


class ConstantVelocityKalman(_SampleFilter):
    """Constant-velocity Kalman filter per element (as EventHands), with the real time step of each sample.

    State ``(position, velocity)``; process noise: white acceleration of spectral density ``q``
    (units²/s³), ``Q = q·[[dt³/3, dt²/2], [dt²/2, dt]]``; measurement noise variance ``r`` (units²).
    Defaults suit joints in metres: ``r = (3 mm)²``, ``q = 1 m²/s³``. A fresh element starts at its first
    measurement with zero velocity and covariance ``diag(r, initial_velocity_var)``.
    """

    def __init__(
        self, q: ArrayLike = 1.0, r: ArrayLike = 9e-6, initial_velocity_var: ArrayLike = 1.0
    ) -> None:
        super().__init__()
        for name, value in (("q", q), ("r", r), ("initial_velocity_var", initial_velocity_var)):
            arr = np.asarray(value, dtype=np.float64)
            if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
                raise ValueError(f"ConstantVelocityKalman: {name} must be > 0, got {value!r}")
        self.q = np.asarray(q, np.float64)
        self.r = np.asarray(r, np.float64)
        self.v0 = np.asarray(initial_velocity_var, np.float64)
        self._state: tuple[np.ndarray, ...] | None = None  # pos, vel, P00, P01, P11

    def reset_all(self) -> None:
        """Forget everything, including the sample shape and the last timestamp (parameters are kept)."""
        _SampleFilter.__init__(self)
        self._state = None

    def __call__(self, x: ArrayLike, t_s: float) -> ArrayLike:
        """Filter one sample ``x`` taken at ``t_s`` seconds; returns the filtered position."""
        arr, dt = self._prepare(x, t_s)
        assert self._fresh is not None
        r = np.broadcast_to(self.r, arr.shape)
        if self._state is None or dt is None:
            self._state = (
                arr.copy(),
                np.zeros_like(arr),
                r.copy(),
                np.zeros_like(arr),
                np.broadcast_to(self.v0, arr.shape).copy(),
            )
            self._fresh[...] = False
            return self._out(arr)
        pos, vel, p00, p01, p11 = self._state
        q = self.q
        # predict
        pos_p = pos + dt * vel
        p00p = p00 + 2 * dt * p01 + dt * dt * p11 + q * dt**3 / 3
        p01p = p01 + dt * p11 + q * dt**2 / 2
        p11p = p11 + q * dt
        # update with measurement of the position
        s = p00p + r
        k0, k1 = p00p / s, p01p / s
        innov = arr - pos_p
        pos_n = pos_p + k0 * innov
        vel_n = vel + k1 * innov
        p00n, p01n, p11n = (1 - k0) * p00p, (1 - k0) * p01p, p11p - k1 * p01p
        fresh = self._fresh
        self._state = (
            np.where(fresh, arr, pos_n),
            np.where(fresh, 0.0, vel_n),
            np.where(fresh, r, p00n),
            np.where(fresh, 0.0, p01n),
            np.where(fresh, np.broadcast_to(self.v0, arr.shape), p11n),
        )
        fresh[...] = False
        return self._out(self._state[0])


# --- rotations: axis-angle <-> continuous 6D -----------------------------------------------------------


def _rodrigues(aa: np.ndarray) -> np.ndarray:
    """Axis-angle ``(..., 3)`` radians → rotation matrices ``(..., 3, 3)``."""
    theta = np.linalg.norm(aa, axis=-1, keepdims=True)
    small = theta < 1e-8
    k = aa / np.where(small, 1.0, theta)
    kx, ky, kz = k[..., 0], k[..., 1], k[..., 2]
    zero = np.zeros_like(kx)
    K = np.stack([zero, -kz, ky, kz, zero, -kx, -ky, kx, zero], axis=-1).reshape((*aa.shape[:-1], 3, 3))
    th = theta[..., None]
    eye = np.broadcast_to(np.eye(3), K.shape)
    R = eye + np.sin(th) * K + (1 - np.cos(th)) * (K @ K)
    # first order for tiny angles: R ≈ I + [aa]×
    ax, ay, az = aa[..., 0], aa[..., 1], aa[..., 2]
    skew = np.stack([zero, -az, ay, az, zero, -ax, -ay, ax, zero], axis=-1).reshape(K.shape)
    return np.where(small[..., None], eye + skew, R)


def axis_angle_to_rot6d(aa: np.ndarray) -> np.ndarray:
    """Axis-angle ``(..., 3)`` → 6D ``(..., 6)``: the first two columns of the rotation matrix."""
    R = _rodrigues(np.asarray(aa, np.float64))
    return np.concatenate([R[..., :, 0], R[..., :, 1]], axis=-1)


def rot6d_to_axis_angle(r6: np.ndarray) -> np.ndarray:
    """6D ``(..., 6)`` → axis-angle ``(..., 3)`` (Gram–Schmidt, then the rotation log through quaternions)."""
    from scipy.spatial.transform import Rotation

    r6 = np.asarray(r6, np.float64)
    a, b = r6[..., :3], r6[..., 3:]
    c1 = a / np.maximum(np.linalg.norm(a, axis=-1, keepdims=True), 1e-12)
    b = b - np.sum(c1 * b, axis=-1, keepdims=True) * c1
    c2 = b / np.maximum(np.linalg.norm(b, axis=-1, keepdims=True), 1e-12)
    c3 = np.cross(c1, c2)
    R = np.stack([c1, c2, c3], axis=-1)
    flat = R.reshape(-1, 3, 3)
    return Rotation.from_matrix(flat).as_rotvec().reshape((*r6.shape[:-1], 3))


# --- pose smoothing ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class SmoothingConfig:
    """Smoothing settings (``conf/predict.yaml`` ``smoothing:``).

    ``method``: ``"one_euro"`` (default), ``"kalman"`` or ``"none"``. 1€ parameters per quantity: joints and
    ``transl`` in metres (``beta_m`` s/m), 6D rotation and PCA/shape coefficients unitless (``beta_unit``).
    Kalman: ``q_m`` (m²/s³), ``r_m`` (m²) for metres, ``q_unit``, ``r_unit`` for unitless quantities.
    """

    method: str = "one_euro"
    min_cutoff_hz: float = 1.0
    beta_m: float = 20.0
    beta_unit: float = 0.5
    d_cutoff_hz: float = 1.0
    q_m: float = 1.0
    r_m: float = 9e-6
    q_unit: float = 20.0
    r_unit: float = 1e-2

    def __post_init__(self) -> None:
        if self.method not in ("one_euro", "kalman", "none"):
            raise ValueError(f"smoothing.method must be one_euro, kalman or none, got {self.method!r}")


_METRE_KEYS = ("joints", "transl")


class PoseSmoother:
    """Smooth per-step hand outputs of both hands; a hand's filters restart whenever it is not tracked.

    ``__call__(values, t_s, active)`` takes a mapping with ``joints (2,21,3)``, ``global_orient (2,3)``,
    ``hand_pose (2,P)``, ``betas (2,10)``, ``transl (2,3)`` (any subset, fixed from the first call) and
    ``active (2,)`` bool (valid window and hand present); returns the same keys smoothed. Inactive hands are
    passed through and their filters reset, so smoothing never bridges a gap or an absence. All quantities
    of a step go through one vectorised filter call.
    """

    def __init__(self, config: SmoothingConfig | None = None) -> None:
        self.config = config or SmoothingConfig()
        self._filter: OneEuroFilter | ConstantVelocityKalman | None = None
        self._layout: list[tuple[str, tuple[int, ...], int, int]] | None = None
        self._hand_of: np.ndarray | None = None
        self._neutral: np.ndarray | None = None

    def _build(self, values: Mapping[str, np.ndarray]) -> None:
        layout, offset, units, hands = [], 0, [], []
        for key in sorted(values):
            arr = np.asarray(values[key])
            if arr.shape[0] != 2:
                raise ValueError(f"PoseSmoother: {key!r} must have a leading hand axis of 2, got {arr.shape}")
            shape = (*arr.shape[:-1], 6) if key == "global_orient" else arr.shape
            size = int(np.prod(shape))
            layout.append((key, shape, offset, size))
            units.append(np.full(size, key in _METRE_KEYS))
            hands.append(np.repeat(np.arange(2), size // 2))
            offset += size
        metre = np.concatenate(units)
        cfg = self.config
        if cfg.method == "kalman":
            self._filter = ConstantVelocityKalman(
                q=np.where(metre, cfg.q_m, cfg.q_unit), r=np.where(metre, cfg.r_m, cfg.r_unit)
            )
        else:
            self._filter = OneEuroFilter(
                cfg.min_cutoff_hz, np.where(metre, cfg.beta_m, cfg.beta_unit), cfg.d_cutoff_hz
            )
        self._layout = layout
        self._hand_of = np.concatenate(hands)
        self._neutral = np.zeros(offset)  # what inactive or non-finite entries become inside the filter
        for key, _shape, off, size in layout:
            if key == "global_orient":
                self._neutral[off : off + size] = np.tile([1.0, 0, 0, 0, 1.0, 0], size // 6)

    def reset(self) -> None:
        """Restart all filters (e.g. at a new recording)."""
        if self._filter is not None:
            self._filter.reset_all()

    def __call__(
        self, values: Mapping[str, np.ndarray], t_s: float, active: np.ndarray
    ) -> dict[str, np.ndarray]:
        """Smooth one step (see the class docstring)."""
        if self.config.method == "none":
            return {k: np.asarray(v) for k, v in values.items()}
        if self._layout is None:
            self._build(values)
        assert self._layout is not None and self._filter is not None and self._hand_of is not None
        active = np.asarray(active, bool)
        parts = []
        for key, shape, _, _ in self._layout:
            arr = np.asarray(values[key], np.float64)
            if key == "global_orient":
                arr = axis_angle_to_rot6d(arr)
            if arr.shape != shape:
                raise ValueError(f"PoseSmoother: {key!r} has shape {arr.shape}, expected {shape}")
            parts.append(arr.reshape(-1))
        flat = np.concatenate(parts)
        inactive = ~active[self._hand_of]
        flat = np.where(inactive | ~np.isfinite(flat), self._neutral, flat)
        self._filter.reset(inactive)
        out_flat = np.asarray(self._filter(flat, t_s))
        self._filter.reset(inactive)
        out: dict[str, np.ndarray] = {}
        for key, shape, offset, size in self._layout:
            arr = out_flat[offset : offset + size].reshape(shape)
            if key == "global_orient":
                arr = rot6d_to_axis_angle(arr)
            raw = np.asarray(values[key], np.float64)
            hand_active = active.reshape((2,) + (1,) * (raw.ndim - 1))
            out[key] = np.where(hand_active, arr, raw).astype(np.asarray(values[key]).dtype, copy=False)
        return out

    def smooth_batch(
        self, values: Mapping[str, np.ndarray], t_s: np.ndarray, active: np.ndarray
    ) -> dict[str, np.ndarray]:
        """Smooth ``B`` consecutive steps: arrays with a leading step axis ``(B, 2, ...)``, ``t_s (B,)``,
        ``active (B, 2)``; the same result as calling the smoother step by step (tested), with the rotation
        conversions and packing vectorised over the batch."""
        if self.config.method == "none":
            return {k: np.asarray(v) for k, v in values.items()}
        B = len(t_s)
        if B == 0:
            return {k: np.asarray(v) for k, v in values.items()}
        if self._layout is None:
            self._build({k: np.asarray(v)[0] for k, v in values.items()})
        assert self._layout is not None and self._filter is not None and self._hand_of is not None
        active = np.asarray(active, bool)
        parts = []
        for key, shape, _, _ in self._layout:
            arr = np.asarray(values[key], np.float64)
            if key == "global_orient":
                arr = axis_angle_to_rot6d(np.nan_to_num(arr))
            if arr.shape[1:] != shape:
                raise ValueError(
                    f"PoseSmoother: {key!r} has shape {arr.shape[1:]} per step, expected {shape}"
                )
            parts.append(arr.reshape(B, -1))
        flat = np.concatenate(parts, axis=1)
        inactive = ~active[:, self._hand_of]  # (B, D)
        flat = np.where(inactive | ~np.isfinite(flat), self._neutral, flat)
        out_flat = np.empty_like(flat)
        f = self._filter
        for i in range(B):
            f.reset(inactive[i])
            out_flat[i] = f(flat[i], float(t_s[i]))
            f.reset(inactive[i])
        out: dict[str, np.ndarray] = {}
        for key, shape, offset, size in self._layout:
            arr = out_flat[:, offset : offset + size].reshape(B, *shape)
            if key == "global_orient":
                arr = rot6d_to_axis_angle(arr)
            raw = np.asarray(values[key])
            hand_active = active.reshape((B, 2) + (1,) * (raw.ndim - 2))
            out[key] = np.where(hand_active, arr, raw).astype(raw.dtype, copy=False)
        return out
