"""Adaptive temporal sampling of sub-frames driven by the exact projected scene motion.

ESIM's flow criterion with *known* flow (building_blocks §2.6): sub-frame times are refined until no tracked
point moves more than ``max_px`` pixels between consecutive sub-frames, and (optionally) no brightness
scalar changes by more than ``max_log_brightness_step`` in log units, with ``min_step_us``/``max_step_us``
limits. The motion is evaluated exactly at every candidate time (no flow estimation).

``grid_jitter`` (0–1, default 0) moves the points of the starting grid by up to ±``grid_jitter``/2 of a
step, so the sub-frame times do not form a fixed ``1/max_step_us`` lattice: the events are uneven within
each sub-frame interval (fewer early: point-sampled edges, see ``scene.optical_blur_px``), which on a
lattice puts a line at 200 Hz (and 400 Hz) into the event-rate spectrum (docs/sim_to_real.md,
"Event-rate spectrum").
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

__all__ = ["SamplingResult", "adaptive_sample_times", "interval_costs", "jittered_grid"]

TrackFn = Callable[[np.ndarray], np.ndarray]
"""``track(t_us (N,) int64) -> (N, P, 2)`` float pixel positions; NaN for points that do not exist at t."""

BrightnessFn = Callable[[np.ndarray], np.ndarray]
"""``brightness(t_us (N,) int64) -> (N, K)`` positive scalars (e.g. light intensities)."""


@dataclass(frozen=True)
class SamplingResult:
    """Sub-frame times and the per-interval motion that was certified.

    ``t_us`` (N,) int64 strictly increasing, first = start, last = end; ``max_disp_px`` (N-1,) the largest
    projected displacement of any tracked point over each interval; ``max_dlogb`` (N-1,) the largest log
    brightness change; ``num_unresolved`` intervals that hit ``min_step_us`` and still exceed a bound;
    ``num_evaluations`` calls' worth of time samples evaluated.
    """

    t_us: np.ndarray
    max_disp_px: np.ndarray
    max_dlogb: np.ndarray
    num_unresolved: int
    num_evaluations: int


def _max_displacement(points: np.ndarray) -> np.ndarray:
    """(N,P,2) → (N-1,) max over points of the displacement between consecutive samples (NaN ignored)."""
    if points.shape[0] < 2 or points.shape[1] == 0:
        return np.zeros(max(points.shape[0] - 1, 0))
    step = np.linalg.norm(np.diff(points, axis=0), axis=-1)
    step = np.where(np.isfinite(step), step, 0.0)
    return step.max(axis=1)


def _max_log_step(brightness: np.ndarray | None, n: int) -> np.ndarray:
    if brightness is None or brightness.shape[1] == 0:
        return np.zeros(max(n - 1, 0))
    log_b = np.log(np.maximum(brightness, 1e-12))
    return np.abs(np.diff(log_b, axis=0)).max(axis=1)


def interval_costs(
    points: np.ndarray, brightness: np.ndarray | None, max_px: float, max_log_brightness_step: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-interval cost ``max(disp/max_px, dlogb/max_dlogb)`` (≤ 1 means the interval satisfies both bounds).

    Returns ``(cost (N-1,), disp (N-1,) px, dlogb (N-1,))``.
    """
    disp = _max_displacement(points)
    dlogb = _max_log_step(brightness, points.shape[0])
    cost = disp / max_px
    if brightness is not None:
        cost = np.maximum(cost, dlogb / max_log_brightness_step)
    return cost, disp, dlogb


def jittered_grid(
    t_start_us: int, t_end_us: int, max_step_us: int, grid_jitter: float, rng: np.random.Generator | None
) -> np.ndarray:
    """Strictly increasing int64 µs grid from ``t_start_us`` to ``t_end_us`` (both included), no step longer
    than ``max_step_us``.

    ``grid_jitter`` = 0: the uniform grid of ``ceil(span / max_step_us)`` steps. ``grid_jitter`` = j > 0: the
    uniform grid of step ``s ≤ max_step_us / (1 + j)`` with every inner point moved by a uniform offset in
    ``±j·s/2`` (drawn from ``rng``), so consecutive grids share no common period and no step exceeds
    ``max_step_us``.
    """
    if not 0.0 <= grid_jitter <= 1.0:
        raise ValueError(f"grid_jitter must be in [0, 1], got {grid_jitter}")
    span = t_end_us - t_start_us
    margin_us = 2.0 if grid_jitter > 0.0 else 0.0  # rounding to µs moves a jittered point by ≤ 0.5 µs
    num_steps = max(1, int(np.ceil((span * (1.0 + grid_jitter) + margin_us) / max_step_us)))
    grid = np.linspace(t_start_us, t_end_us, num_steps + 1)
    if grid_jitter > 0.0 and num_steps > 1:
        if rng is None:
            raise ValueError("grid_jitter > 0 needs a random generator (rng)")
        grid[1:-1] += rng.uniform(-0.5, 0.5, size=num_steps - 1) * (grid_jitter * span / num_steps)
    times = np.unique(grid.round().astype(np.int64))
    return times[(times >= t_start_us) & (times <= t_end_us)]


def adaptive_sample_times(
    track: TrackFn,
    t_start_us: int,
    t_end_us: int,
    *,
    max_px: float = 0.5,
    min_step_us: int = 10,
    max_step_us: int = 5000,
    brightness: BrightnessFn | None = None,
    max_log_brightness_step: float = 0.05,
    max_iterations: int = 30,
    grid_jitter: float = 0.0,
    rng: np.random.Generator | None = None,
) -> SamplingResult:
    """Choose sub-frame times in ``[t_start_us, t_end_us]`` so every interval satisfies the motion bounds.

    Starts from a uniform grid with step ``max_step_us`` and repeatedly splits every violating interval into
    ``ceil(cost·1.1)`` equal parts (evaluating ``track``/``brightness`` only at the new times), never below
    ``min_step_us``. Because the motion is re-evaluated at the refined times, the bound is certified on the
    returned samples (not extrapolated from a coarse flow estimate). ``grid_jitter`` / ``rng``: the
    starting grid is :func:`jittered_grid` (0: the uniform grid, as before).
    """
    t_start_us, t_end_us = int(t_start_us), int(t_end_us)
    if t_end_us <= t_start_us:
        raise ValueError(f"t_end_us must be > t_start_us, got {t_start_us}..{t_end_us}")
    if not (max_px > 0 and max_log_brightness_step > 0):
        raise ValueError(
            f"max_px and max_log_brightness_step must be > 0, got {max_px}, {max_log_brightness_step}"
        )
    if not 1 <= min_step_us <= max_step_us:
        raise ValueError(f"need 1 <= min_step_us <= max_step_us, got {min_step_us}, {max_step_us}")

    def evaluate(t: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        pts = np.asarray(track(t), dtype=np.float64)
        if pts.ndim != 3 or pts.shape[0] != t.shape[0] or pts.shape[2] != 2:
            raise ValueError(f"track(t) must return (N,P,2) pixel positions, got shape {pts.shape}")
        bri = None
        if brightness is not None:
            bri = np.asarray(brightness(t), dtype=np.float64).reshape(t.shape[0], -1)
        return pts, bri

    times = jittered_grid(t_start_us, t_end_us, max_step_us, grid_jitter, rng)
    points, bright = evaluate(times)
    evaluations = times.size
    for _ in range(max_iterations):
        cost, _, _ = interval_costs(points, bright, max_px, max_log_brightness_step)
        length = np.diff(times)
        splittable = (cost > 1.0) & (length >= 2 * min_step_us)
        if not splittable.any():
            break
        idx = np.flatnonzero(splittable)
        parts = np.minimum(np.ceil(cost[idx] * 1.1), length[idx] // min_step_us).astype(np.int64)
        parts = np.maximum(parts, 2)
        inner = parts - 1
        owner = np.repeat(idx, inner)
        rank = np.arange(owner.size) - np.repeat(np.cumsum(inner) - inner, inner) + 1
        frac = rank / np.repeat(parts, inner)
        new_t = (times[owner] + frac * length[owner]).round().astype(np.int64)
        new_t = np.setdiff1d(np.unique(new_t), times)
        if new_t.size == 0:
            break
        new_points, new_bright = evaluate(new_t)
        evaluations += new_t.size
        times = np.concatenate([times, new_t])
        order = np.argsort(times, kind="stable")
        times = times[order]
        points = np.concatenate([points, new_points])[order]
        if bright is not None and new_bright is not None:
            bright = np.concatenate([bright, new_bright])[order]
    cost, disp, dlogb = interval_costs(points, bright, max_px, max_log_brightness_step)
    return SamplingResult(
        t_us=times,
        max_disp_px=disp,
        max_dlogb=dlogb,
        num_unresolved=int((cost > 1.0).sum()),
        num_evaluations=int(evaluations),
    )
