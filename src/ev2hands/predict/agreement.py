"""Label-free agreement of a tracked recording with its own events (real recordings have no 3D labels).

**Density lift.** At a step with at least one present hand, each present hand's box is the 2D bounding box
of its 21 projected joints, widened by ``margin`` (15 %) of its larger side on every side (the joints lie
inside the silhouette: the margin stands for the palm and finger widths). With ``f_events`` the fraction
of the step's window events (the extended window the network saw) inside the union of the boxes and
``f_area`` the fraction of the sensor the union covers (boxes clipped to the sensor), the step's lift is
``f_events / f_area`` (0 when no box reaches the sensor). Boxes that hold the events no better than any
other place give 1; boxes on the events give more (at most ``1 / f_area``).

**Constant baseline.** The same lift for a constant prediction: per hand the recording's median 2D joints
(median over the valid steps where that hand is present), with the tracker's own presence, so only *where*
the hands are is compared. A tracker that follows the events beats it; one that outputs a canned pose
does not.

**Wild steps.** A present hand is *wild* when any of its joints is non-finite or behind the camera, or when
the centre of its projected joints' box lies more than half the sensor's width (height) outside the sensor,
i.e. outside ``[-W/2, 3W/2] × [-H/2, 3H/2]`` pixels. A step is wild when one of its present hands is; the
wild share is over the valid steps with at least one present hand.

Pixels: the tracker computes this in the training camera's pixels (where its events are), over the
footprint of the recording's sensor there (:func:`sensor_footprint`; area ratios are unchanged by the
mapping); wildness is judged on ``joints_2d`` in the recording's pixels. ``docs/tracking.md`` has the
figures measured on the shared real recordings.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from .camera import CameraSpec

__all__ = [
    "BOX_MARGIN",
    "AgreementAccumulator",
    "agreement_summary",
    "constant_joints_2d",
    "density_lift",
    "hand_boxes",
    "sensor_footprint",
    "union_box_area",
    "wild_hands",
]

#: Box widening, as a fraction of the joints box's larger side added on every side.
BOX_MARGIN = 0.15
_CHUNK_EVENTS = 1 << 20


def hand_boxes(joints_2d: np.ndarray, margin: float = BOX_MARGIN) -> np.ndarray:
    """Boxes ``(..., 4)`` = ``(u0, v0, u1, v1)`` px of joints ``(..., 21, 2)`` px, widened by ``margin``
    times the larger side on every side; NaN where a joint is non-finite."""
    uv = np.asarray(joints_2d, np.float64)
    lo, hi = uv.min(axis=-2), uv.max(axis=-2)  # NaN propagates
    pad = margin * np.max(hi - lo, axis=-1, keepdims=True)
    return np.concatenate([lo - pad, hi + pad], axis=-1)


def sensor_footprint(recording: CameraSpec, training: CameraSpec) -> np.ndarray:
    """``(u0, v0, u1, v1)`` training pixels covered by the recording's sensor (``u_t = K_t K_r⁻¹ u_r``),
    clipped to the training sensor."""
    M = training.K @ np.linalg.inv(recording.K)
    corners = M @ np.array([[0.0, recording.width], [0.0, recording.height], [1.0, 1.0]])
    u, v = corners[0] / corners[2], corners[1] / corners[2]
    return np.array(
        [max(u.min(), 0.0), max(v.min(), 0.0), min(u.max(), training.width), min(v.max(), training.height)]
    )


def _clip(boxes: np.ndarray, sensor: np.ndarray) -> np.ndarray:
    """Boxes clipped to ``sensor``; empty (zero-area) where they miss it or are NaN."""
    b = np.nan_to_num(np.asarray(boxes, np.float64), nan=-np.inf)
    out = np.stack(
        [np.clip(b[..., 0], sensor[0], sensor[2]), np.clip(b[..., 1], sensor[1], sensor[3]),
         np.clip(b[..., 2], sensor[0], sensor[2]), np.clip(b[..., 3], sensor[1], sensor[3])], axis=-1,
    )  # fmt: skip
    bad = ~np.all(np.isfinite(np.asarray(boxes, np.float64)), axis=-1)
    out[bad] = sensor[0], sensor[1], sensor[0], sensor[1]
    return out


def _area(b: np.ndarray) -> np.ndarray:
    return np.maximum(b[..., 2] - b[..., 0], 0.0) * np.maximum(b[..., 3] - b[..., 1], 0.0)


def union_box_area(boxes: np.ndarray, present: np.ndarray, sensor: np.ndarray) -> np.ndarray:
    """Area ``(S,)`` px² of the union of the present boxes ``(S, 2, 4)`` clipped to ``sensor``."""
    b = _clip(boxes, sensor)
    on = np.asarray(present, bool)
    a = _area(b) * on
    inter = np.concatenate([np.maximum(b[:, 0, :2], b[:, 1, :2]), np.minimum(b[:, 0, 2:], b[:, 1, 2:])], -1)
    return a.sum(1) - _area(inter) * on.all(1)


def density_lift(
    x: np.ndarray,
    y: np.ndarray,
    offsets: np.ndarray,
    boxes: np.ndarray,
    present: np.ndarray,
    sensor: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-step density lift of the present boxes (module docstring).

    Args:
        x, y: event pixels ``(N,)`` (integers; an event stands at its pixel centre ``+ 0.5``).
        offsets: ``(S + 1,)`` step ``s`` owns events ``offsets[s]:offsets[s+1]``.
        boxes: ``(S, 2, 4)`` ``(u0, v0, u1, v1)`` px per hand; ``present (S, 2)`` bool.
        sensor: ``(u0, v0, u1, v1)`` px, the area events can fall in.

    Returns:
        ``lift (S,)`` (NaN at steps with no present hand or no event, 0 where no box reaches the sensor),
        ``f_events (S,)`` and ``f_area (S,)``.
    """
    offsets = np.asarray(offsets, np.int64)
    counts = np.diff(offsets)
    present = np.asarray(present, bool)
    clipped = np.where(present[..., None], _clip(boxes, sensor), np.nan)  # absent hand: never inside
    hits = np.zeros(len(counts))
    chunk = max(1, int(_CHUNK_EVENTS // max(counts.mean() if len(counts) else 1, 1)))
    for a in range(0, len(counts), chunk):  # bounded memory: ~_CHUNK_EVENTS events at a time
        b = min(a + chunk, len(counts))
        step = np.repeat(np.arange(a, b), counts[a:b])
        u = np.asarray(x[offsets[a] : offsets[b]], np.float32) + np.float32(0.5)
        v = np.asarray(y[offsets[a] : offsets[b]], np.float32) + np.float32(0.5)
        inside = np.zeros(len(step), bool)
        for h in range(clipped.shape[1]):  # two hands
            box = clipped[:, h].astype(np.float32)[step]
            inside |= (u >= box[:, 0]) & (u < box[:, 2]) & (v >= box[:, 1]) & (v < box[:, 3])
        hits[a:b] = np.bincount(step - a, weights=inside, minlength=b - a)
    with np.errstate(invalid="ignore", divide="ignore"):
        f_events = hits / counts
        sensor_area = max((sensor[2] - sensor[0]) * (sensor[3] - sensor[1]), 1e-12)
        f_area = union_box_area(boxes, present, sensor) / sensor_area
        lift = np.where(f_area > 0, f_events / np.where(f_area > 0, f_area, 1.0), 0.0)
    lift = np.where(present.any(1) & (counts > 0), lift, np.nan)
    return lift, f_events, f_area


def wild_hands(
    joints_2d: np.ndarray, width: int, height: int, joints_z: np.ndarray | None = None
) -> np.ndarray:
    """``(..., 2)`` bool: hands whose joints ``(..., 2, 21, 2)`` px are wild on a ``width × height``
    sensor (a non-finite joint, a joint with ``joints_z <= 0`` m, or the box centre more than half the
    sensor's size outside it; module docstring)."""
    uv = np.asarray(joints_2d, np.float64)
    bad = ~np.all(np.isfinite(uv), axis=(-1, -2))
    if joints_z is not None:
        bad |= np.any(~(np.asarray(joints_z) > 0), axis=-1)
    with np.errstate(invalid="ignore"):
        centre = 0.5 * (uv.min(-2) + uv.max(-2))
        far = (
            (centre[..., 0] < -width / 2) | (centre[..., 0] > 1.5 * width)
            | (centre[..., 1] < -height / 2) | (centre[..., 1] > 1.5 * height)
        )  # fmt: skip
    return bad | far


def constant_joints_2d(joints_2d: np.ndarray, present: np.ndarray) -> np.ndarray:
    """The constant prediction ``(2, 21, 2)`` px: per hand and joint the median over the steps where the
    hand is present (``joints_2d (T, 2, 21, 2)``, ``present (T, 2)``) of the finite values; NaN for a hand
    never present."""
    uv = np.asarray(joints_2d, np.float64).copy()
    uv[~np.asarray(present, bool)] = np.nan
    out = np.full(uv.shape[1:], np.nan)
    for h in range(uv.shape[1]):  # two hands
        if np.isfinite(uv[:, h]).any():
            out[h] = np.nanmedian(uv[:, h], axis=0)
    return out


def _stats(values: np.ndarray) -> tuple[float, float]:
    v = values[np.isfinite(values)]
    return (float(v.mean()), float(np.median(v))) if len(v) else (float("nan"), float("nan"))


def agreement_summary(
    x: np.ndarray,
    y: np.ndarray,
    offsets: np.ndarray,
    joints_uv: np.ndarray,
    present: np.ndarray,
    sensor: np.ndarray,
    constant_uv: np.ndarray,
    wild: np.ndarray,
    margin: float = BOX_MARGIN,
) -> dict[str, Any]:
    """The figures written to ``summary.json`` (``agreement``); undefined ones (no measured step, a
    constant lift of 0) are None (JSON null).

    ``x, y, offsets``: the window events of ``S`` measured steps (:func:`density_lift`); ``joints_uv
    (S, 2, 21, 2)`` and ``constant_uv (2, 21, 2)`` in the same pixels as the events; ``present (S, 2)``;
    ``wild (P,)`` bool, one per valid step with a present hand (all such steps, not only the measured).
    """
    present = np.asarray(present, bool)
    boxes = hand_boxes(joints_uv, margin)
    const_boxes = np.broadcast_to(hand_boxes(constant_uv, margin), boxes.shape)
    lift, _, f_area = density_lift(x, y, offsets, boxes, present, sensor)
    const_lift, _, const_area = density_lift(x, y, offsets, const_boxes, present, sensor)
    mean, median = _stats(lift)
    c_mean, c_median = _stats(const_lift)
    measured = np.isfinite(lift)
    wild = np.asarray(wild, bool)
    out = {
        "present_steps": len(wild),
        "measured_steps": int(measured.sum()),
        "lift_mean": mean,
        "lift_median": median,
        "constant_lift_mean": c_mean,
        "constant_lift_median": c_median,
        "lift_vs_constant": mean / c_mean if c_mean > 0 else float("nan"),
        "box_area_mean": float(f_area[measured].mean()) if measured.any() else float("nan"),
        "constant_box_area_mean": float(const_area[measured].mean()) if measured.any() else float("nan"),
        "wild_steps": int(wild.sum()),
        "wild_pct": 100.0 * float(wild.mean()) if len(wild) else float("nan"),
        "box_margin": float(margin),
    }
    return {k: None if isinstance(v, float) and not np.isfinite(v) else v for k, v in out.items()}


class AgreementAccumulator:
    """Keeps the window events and joints of up to ``max_steps`` valid steps with a present hand while
    tracking (every ``stride``-th window index; the stride doubles whenever the cap is passed, so the kept
    steps stay evenly spread over any recording), each window thinned to at most ``max_events`` events
    (evenly strided). Memory ≤ ``max_steps · max_events · 4`` bytes (16 MB by default)."""

    def __init__(self, max_steps: int = 2048, max_events: int = 2048) -> None:
        self.max_steps, self.max_events = int(max_steps), int(max_events)
        self.stride = 1
        self.steps: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def add(self, batch: Any) -> None:
        """Take a :class:`~ev2hands.predict.tracker.TrackBatch` (needs ``window_xy``/``window_offsets``)."""
        if batch.window_offsets is None or not len(batch):
            return
        keep = batch.valid & batch.present.any(1) & (batch.index % self.stride == 0)
        for i in np.flatnonzero(keep):
            s, e = int(batch.window_offsets[i]), int(batch.window_offsets[i + 1])
            step = max(1, -(-(e - s) // self.max_events))
            self.steps[int(batch.index[i])] = (
                batch.window_xy[s:e:step].copy(), batch.joints[i].copy(), batch.present[i].copy()
            )  # fmt: skip
        while len(self.steps) > self.max_steps:
            self.stride *= 2
            self.steps = {k: v for k, v in self.steps.items() if k % self.stride == 0}

    def summary(
        self,
        arrays: Mapping[str, np.ndarray],
        training: CameraSpec,
        recording: CameraSpec,
    ) -> dict[str, Any]:
        """:func:`agreement_summary` of the kept steps; the constant and the wild share from all rows of
        ``arrays`` (``predictions.npz`` arrays: ``joints`` m, ``joints_2d`` px, ``present``, ``valid``)."""
        valid, present = np.asarray(arrays["valid"], bool), np.asarray(arrays["present"], bool)
        active = present & valid[:, None]
        rows = active.any(1)
        wild_h = wild_hands(arrays["joints_2d"], recording.width, recording.height, arrays["joints"][..., 2])
        wild = (wild_h & active).any(1)[rows]
        constant = constant_joints_2d(training.project(arrays["joints"]), active)
        keys = sorted(self.steps)
        if keys:
            xy = [self.steps[k][0] for k in keys]
            events = np.concatenate(xy)
            offsets = np.concatenate([[0], np.cumsum([len(a) for a in xy])])
            joints = np.stack([self.steps[k][1] for k in keys])
            pres = np.stack([self.steps[k][2] for k in keys])
        else:
            events, offsets = np.zeros((0, 2), np.uint16), np.zeros(1, np.int64)
            joints, pres = np.zeros((0, 2, 21, 3)), np.zeros((0, 2), bool)
        out = agreement_summary(
            events[:, 0], events[:, 1], offsets, training.project(joints), pres,
            sensor_footprint(recording, training), constant, wild,
        )  # fmt: skip
        out["step_stride"] = self.stride
        return out
