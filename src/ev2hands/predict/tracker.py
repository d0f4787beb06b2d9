"""The streaming tracker: events in, both hands in 3D out at every window step, in temporal order, causally.

Stages per batch of windows (timed in :attr:`Tracker.timings`, seconds): ``reading`` (the chunk source),
``windowing`` (:class:`~ev2hands.predict.windowing.StreamWindower`, incl. the camera mapping),
``event_cloud`` (the representation), ``network``, ``filter`` (presence hysteresis and smoothing),
``hand_model`` (meshes from the smoothed parameters, only when asked for) and ``writing`` (the exporters).

Rows: one per window step (every ``stride_us``; long silences: one span, below). A window is **valid**
when it holds at least ``min_valid_events`` events, its newest event is at most ``max_event_age_us`` old and
it reaches back at most ``max_span_us`` (so a gap in the stream, where the Ev2Hands-R rule would reach far
into the past, gives "no data"); invalid rows skip the network, have ``present = False`` and NaN poses.
Per-hand presence uses hysteresis on ``sigmoid(presence_logit)``: a hand turns on at ``p >= presence_on``,
off at ``p <= presence_off`` (and at every invalid row), else keeps its state. Rows of a valid window whose
hand is absent hold the network's raw output (mask with ``present``).

Long silences: a run of at least ``gap_min_steps`` no-data steps (whole batches whose windows hold no event
newer than ``max(max_event_age_us, window_us)``, see :mod:`ev2hands.predict.windowing`) is not expanded
into rows but leaves as one empty :class:`TrackBatch` whose ``gap`` is a
:class:`~ev2hands.predict.windowing.NoDataSpan`; the state afterwards is what the rows would have left
(presence off, smoother reset). Memory and time thus follow the events and the steps with data, not the
time span (one outlier timestamp at 1e11 µs was 10^8 rows).
"""

from __future__ import annotations

import functools
import math
import os
import time
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from ev2hands.events.stream import EventStream

from .camera import CameraMapping, CameraSpec
from .filters import PoseSmoother, SmoothingConfig
from .windowing import NoDataSpan, StreamWindower, WindowBatch

__all__ = ["STAGES", "TrackBatch", "TrackResult", "Tracker", "training_camera_spec"]

STAGES = ("reading", "windowing", "event_cloud", "network", "hand_model", "filter", "writing")
_PARAM_KEYS = ("global_orient", "hand_pose", "betas", "transl")
_REPRESENTATIONS = {"ec": 5, "raw": 4, "lnes": 2}


@functools.lru_cache(maxsize=8)
def _hand_model(side: str, num_pca_comps: int) -> Any:
    """The hand model of ``ev2hands.hands`` (default model path), loaded once per process."""
    from ev2hands.hands import load_hand_model

    return load_hand_model(side, num_pca_comps=num_pca_comps)


def training_camera_spec(camera: Mapping[str, Any] | CameraSpec | None) -> CameraSpec:
    """The camera the network was trained on (a checkpoint's ``camera`` dict); ``None`` → DAVIS346 of
    Ev2Hands-S (346×260, f = 130/tan 15° ≈ 485.17 px, c = (173, 130))."""
    if isinstance(camera, CameraSpec):
        return camera
    if camera is None:
        f = 130.0 / math.tan(math.radians(15.0))
        return CameraSpec(346, 260, np.array([[f, 0, 173.0], [0, f, 130.0], [0, 0, 1.0]]))
    return CameraSpec(int(camera["width"]), int(camera["height"]), np.asarray(camera["K"], np.float64))


@dataclass
class TrackBatch:
    """Results of consecutive window steps; leading axis B, hands [left, right].

    ``t_us`` (B,) int64 µs, ``index`` (B,) window index, ``valid`` (B,) bool, ``num_events`` (B,) int64,
    ``global_orient`` (B,2,3) axis-angle rad, ``hand_pose`` (B,2,P), ``betas`` (B,2,10), ``transl`` (B,2,3)
    m, ``joints`` (B,2,21,3) m (recording camera frame), ``joints_2d`` (B,2,21,2) recording pixels,
    ``present`` (B,2) bool, ``presence_prob`` (B,2); optional ``vertices`` (B,2,V,3) m and ``points``:
    ``{index: (N,4) int32 rows (x, y, polarity ±1, predicted class or -1)}`` in training-camera pixels for
    the steps asked for (video); with ``keep_window_events`` ``window_xy (M,2)`` uint16 training-camera
    pixels of the events of every row's window (row ``i``: ``window_offsets[i]:window_offsets[i+1]``,
    empty for invalid rows; ``window_offsets (B+1,)``). A batch with ``gap`` set (a :class:`NoDataSpan`)
    has no rows: it stands for ``gap.num_steps`` no-data steps (``valid = present = False``, NaN poses,
    ``gap.num_events`` events each).
    """

    t_us: np.ndarray
    index: np.ndarray
    valid: np.ndarray
    num_events: np.ndarray
    global_orient: np.ndarray
    hand_pose: np.ndarray
    betas: np.ndarray
    transl: np.ndarray
    joints: np.ndarray
    joints_2d: np.ndarray
    present: np.ndarray
    presence_prob: np.ndarray
    vertices: np.ndarray | None = None
    points: dict[int, np.ndarray] = field(default_factory=dict)
    gap: NoDataSpan | None = None
    window_xy: np.ndarray | None = None
    window_offsets: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.t_us)

    def results(self) -> Iterator[TrackResult]:
        """One :class:`TrackResult` per step."""
        for i in range(len(self)):
            yield TrackResult(
                t_us=int(self.t_us[i]),
                index=int(self.index[i]),
                valid=bool(self.valid[i]),
                num_events=int(self.num_events[i]),
                global_orient=self.global_orient[i],
                hand_pose=self.hand_pose[i],
                betas=self.betas[i],
                transl=self.transl[i],
                joints=self.joints[i],
                joints_2d=self.joints_2d[i],
                present=self.present[i],
                presence_prob=self.presence_prob[i],
                vertices=None if self.vertices is None else self.vertices[i],
                points=self.points.get(int(self.index[i])),
            )


@dataclass(frozen=True)
class TrackResult:
    """One window step: the fields of :class:`TrackBatch` without the leading axis."""

    t_us: int
    index: int
    valid: bool
    num_events: int
    global_orient: np.ndarray
    hand_pose: np.ndarray
    betas: np.ndarray
    transl: np.ndarray
    joints: np.ndarray
    joints_2d: np.ndarray
    present: np.ndarray
    presence_prob: np.ndarray
    vertices: np.ndarray | None = None
    points: np.ndarray | None = None


def _as_chunks(
    source: EventStream | str | os.PathLike[str] | Iterable[EventStream],
    chunk_events: int,
    read_options: dict,
) -> Iterable[EventStream]:
    if isinstance(source, EventStream):
        return (source[i : i + chunk_events] for i in range(0, max(len(source), 1), chunk_events))
    if isinstance(source, (str, os.PathLike)):
        from ev2hands.events.readers import iter_event_chunks

        return iter_event_chunks(Path(source), chunk_events=chunk_events, **read_options)
    if read_options:
        raise ValueError(f"reader options {sorted(read_options)} need a file path as the source")
    return source


class Tracker:
    """Streaming two-hand tracker around a trained network.

    Args:
        net: a ``torch.nn.Module`` mapping ``points (B,N,C)`` (or LNES images ``(B,2,H,W)``) to the output
            dict of ``ev2hands.model`` (``presence_logit``, ``joints``, MANO parameters, ``seg_logits``).
        representation: ``{"name": "ec"|"raw"|"lnes", "num_points", "counts", "window_us" (lnes)}`` as
            stored in the checkpoint.
        camera: the training camera (checkpoint ``camera`` dict or :class:`CameraSpec`; None = DAVIS346).
        recording_camera: the recording's camera (None: the stream's size with the same-vertical-FoV rule,
            see :mod:`ev2hands.predict.camera`).
        window_us, stride_us, min_events: window rule (Ev2Hands-R defaults 2000 µs, 1000 µs, 2048).
        batch_size: windows per network call.
        min_valid_events, max_span_us, max_event_age_us: validity rule (module docstring).
        presence_on, presence_off: hysteresis thresholds on the presence probability: one for both hands or
            ``[left, right]`` (per-hand calibration, :mod:`ev2hands.predict.presence`); None: 0.6 / 0.4.
            :meth:`from_checkpoint` takes them from a calibrated checkpoint when they are not given.
        smoothing: a :class:`SmoothingConfig` (or its fields as a mapping), default 1€.
        compute_vertices: also return meshes (hand model on the smoothed parameters): ``True`` for every
            step, an int ``n`` for every n-th step (window index), the other rows NaN.
        keep_points_every: keep every n-th step's segmented points (0 = none), for the video.
        keep_window_events: return the pixels of every valid window's events (``TrackBatch.window_xy``),
            for the label-free agreement of :mod:`ev2hands.predict.agreement`.
        gap_min_steps: runs of at least this many no-data steps become one ``gap`` record instead of rows
            (module docstring); None keeps one row per step whatever the time span.
        device: torch device; seed: resampling seed (window ``k`` is resampled with the seed of batch
            ``k // batch_size``, so results do not depend on how the source is chunked).
        tta: ``"none"`` or ``"mirror"``: run every window and its horizontal mirror and average them in
            parameter space (:class:`ev2hands.model.tta.MirrorTTA`; about 2x the network's time).
    """

    def __init__(
        self,
        net: Any,
        representation: Mapping[str, Any],
        camera: Mapping[str, Any] | CameraSpec | None = None,
        recording_camera: CameraSpec | None = None,
        window_us: int = 2000,
        stride_us: int = 1000,
        min_events: int | None = 2048,
        batch_size: int = 64,
        min_valid_events: int = 256,
        max_span_us: int = 100_000,
        max_event_age_us: int = 10_000,
        presence_on: float | Sequence[float] | None = 0.6,
        presence_off: float | Sequence[float] | None = 0.4,
        smoothing: SmoothingConfig | Mapping[str, Any] | None = None,
        compute_vertices: bool | int = False,
        keep_points_every: int = 0,
        keep_window_events: bool = False,
        gap_min_steps: int | None = 1000,
        device: str = "cpu",
        seed: int = 0,
        tta: str = "none",
    ) -> None:
        import torch

        from ev2hands.model.tta import with_tta

        rep = dict(representation)
        name = rep.get("name")
        if name not in _REPRESENTATIONS:
            raise ValueError(f"representation name must be one of {sorted(_REPRESENTATIONS)}, got {name!r}")
        in_channels = getattr(net, "in_channels", None)
        if in_channels is not None and int(in_channels) != _REPRESENTATIONS[name]:
            raise ValueError(
                f"representation {name!r} gives {_REPRESENTATIONS[name]} input channels but the network "
                f"takes {in_channels}: the checkpoint was trained on another representation"
            )
        from ev2hands.predict.presence import hysteresis_pair

        presence_on = hysteresis_pair(presence_on, 0.6, "presence_on")
        presence_off = hysteresis_pair(presence_off, 0.4, "presence_off")
        on_arr, off_arr = np.broadcast_to(presence_on, 2), np.broadcast_to(presence_off, 2)
        if not (np.all(off_arr >= 0.0) and np.all(off_arr <= on_arr) and np.all(on_arr <= 1.0)):
            raise ValueError(f"need 0 <= presence_off <= presence_on <= 1, got {presence_off}, {presence_on}")
        self.representation = rep
        self.num_points = int(rep.get("num_points", 2048))
        self.counts = str(rep.get("counts", "raw"))
        self.lnes_window_us = int(rep.get("window_us", 100_000))
        self.device = torch.device(device)
        self.training_camera = training_camera_spec(camera)
        self.tta = str(tta)
        self.net = with_tta(net, self.tta, self.training_camera).to(self.device).eval()
        self.recording_camera = recording_camera
        self.window_us, self.stride_us = int(window_us), int(stride_us)
        self.min_events = None if min_events is None else int(min_events)
        self.batch_size = int(batch_size)
        self.min_valid_events, self.max_span_us = int(min_valid_events), int(max_span_us)
        self.max_event_age_us = int(max_event_age_us)
        self.presence_on: float | tuple[float, float] = presence_on
        self.presence_off: float | tuple[float, float] = presence_off
        if isinstance(smoothing, SmoothingConfig):
            self.smoothing = smoothing
        else:
            self.smoothing = SmoothingConfig(**dict(smoothing or {}))
        self.compute_vertices = int(compute_vertices)
        self.keep_points_every = int(keep_points_every)
        self.keep_window_events = bool(keep_window_events)
        self.gap_min_steps = None if gap_min_steps is None else int(gap_min_steps)
        self.seed = int(seed)
        self.timings: dict[str, float] = dict.fromkeys(STAGES, 0.0)
        self.mapping: CameraMapping | None = None
        self._hand_models: list[Any] | None = None
        self._reset_state()

    @classmethod
    def from_checkpoint(
        cls, ckpt_path: str | os.PathLike[str], map_location: str = "cpu", **kwargs: Any
    ) -> Tracker:
        """Build a tracker from a training checkpoint (``ev2hands.training.checkpoint.load_network``).

        Neither ``presence_on`` nor ``presence_off`` given (or both None): the checkpoint's per-hand
        calibration (``hyper_parameters.presence_calibration``, :mod:`ev2hands.predict.presence`) when it
        has one, else 0.6 / 0.4; one given: it, and the default for the other.
        """
        from ev2hands.predict.presence import calibration_from_hparams
        from ev2hands.training.checkpoint import load_network

        loaded = load_network(ckpt_path, map_location=map_location)
        calibration = calibration_from_hparams(loaded.hparams, ckpt_path)
        if (
            calibration is not None
            and kwargs.get("presence_on") is None
            and kwargs.get("presence_off") is None
        ):
            kwargs["presence_on"], kwargs["presence_off"] = calibration.on, calibration.off
        kwargs.setdefault("device", map_location)
        kwargs.pop("map_location", None)
        return cls(loaded.net, loaded.representation, loaded.camera, **kwargs)

    # -- state -------------------------------------------------------------------------------------------

    def _reset_state(self) -> None:
        self._presence_state = np.zeros(2, bool)
        self._smoother = PoseSmoother(self.smoothing)
        self._batch_no = 0

    # -- running -----------------------------------------------------------------------------------------

    def run(
        self,
        source: EventStream | str | os.PathLike[str] | Iterable[EventStream],
        chunk_events: int = 1 << 18,
        **read_options: Any,
    ) -> Iterator[TrackResult]:
        """Yield a :class:`TrackResult` per window step, in temporal order (see :meth:`run_batches`)."""
        for batch in self.run_batches(source, chunk_events=chunk_events, **read_options):
            yield from batch.results()

    def run_batches(
        self,
        source: EventStream | str | os.PathLike[str] | Iterable[EventStream],
        chunk_events: int = 1 << 18,
        t_origin_us: int | None = None,
        **read_options: Any,
    ) -> Iterator[TrackBatch]:
        """Track a whole source: an :class:`EventStream`, an event file (read lazily in ``chunk_events``
        chunks, ``read_options`` to the reader) or any iterable of time-ordered :class:`EventStream` chunks
        (a live source; a chunk with no events still lets silent windows complete only at the end). Yields
        :class:`TrackBatch` es of ``batch_size`` steps (the last one shorter). Restarts the tracker state."""
        self._reset_state()
        windower = StreamWindower(
            self.window_us, self.stride_us, self.min_events, self.batch_size, t_origin_us,
            history_us=self.lnes_window_us if self.representation["name"] == "lnes" else 0,
            gap_age_us=self.max_event_age_us, gap_min_steps=self.gap_min_steps,
        )  # fmt: skip
        self.mapping = None
        it = iter(_as_chunks(source, int(chunk_events), read_options))
        while True:
            t0 = time.perf_counter()
            chunk = next(it, None)
            self.timings["reading"] += time.perf_counter() - t0
            t0 = time.perf_counter()
            if chunk is None:
                batches = windower.finish()
            else:
                batches = windower.push(*self._map(chunk))
            self.timings["windowing"] += time.perf_counter() - t0
            for wb in batches:
                yield self.process(wb)
            if chunk is None:
                return

    def _map(self, chunk: EventStream) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        if self.mapping is None:
            rec = self.recording_camera
            if rec is None:
                size = (int(chunk.width), int(chunk.height))
                tr = self.training_camera
                rec = tr if size == (tr.width, tr.height) else CameraSpec.same_vfov(tr, size[0], size[1])
                self.recording_camera = rec
            elif (int(chunk.width), int(chunk.height)) != (rec.width, rec.height) and len(chunk):
                if int(chunk.x.max()) >= rec.width or int(chunk.y.max()) >= rec.height:
                    raise ValueError(
                        f"the stream's sensor is {chunk.width}x{chunk.height} but camera is "
                        f"{rec.width}x{rec.height} and events fall outside it"
                    )
            self.mapping = CameraMapping(rec, self.training_camera)
        x, y, keep = self.mapping.map(chunk.x, chunk.y)
        if keep is None:
            return x, y, chunk.t, chunk.p
        return x, y, chunk.t[keep], chunk.p[keep]

    # -- one batch ---------------------------------------------------------------------------------------

    def _encode(self, wb: WindowBatch, rows: np.ndarray, seed: int) -> np.ndarray:
        from ev2hands.events import representations as reps

        W, H = self.training_camera.width, self.training_camera.height
        name = self.representation["name"]
        if name == "ec":
            clouds = reps.event_clouds(
                wb.x, wb.y, wb.t, wb.p, wb.starts[rows], wb.ends[rows], W, H,
                num_points=self.num_points, counts=self.counts, seed=seed,
            )  # fmt: skip
            return clouds.points
        out = []
        for j, r in enumerate(rows):
            s, e = int(wb.starts[r]), int(wb.ends[r])
            if name == "raw":
                out.append(
                    reps.raw_points(
                        wb.x[s:e], wb.y[s:e], wb.t[s:e], wb.p[s:e], W, H, self.num_points, seed + j
                    )
                )
            else:
                lo = int(np.searchsorted(wb.t, int(wb.t_end_us[r]) - self.lnes_window_us, side="left"))
                out.append(
                    reps.lnes(wb.x[lo:e], wb.y[lo:e], wb.t[lo:e], wb.p[lo:e], W, H,
                              window_us=self.lnes_window_us, t_now_us=int(wb.t_end_us[r]))
                )  # fmt: skip
        return np.stack(out).astype(np.float32)

    def _no_data(self, span: NoDataSpan) -> TrackBatch:
        """The empty batch of a :class:`NoDataSpan`; leaves the state as ``span.num_steps`` invalid rows."""
        P = self._num_pca
        self._presence_state = np.zeros(2, bool)
        if self.smoothing.method != "none":  # what the span's last invalid row does to the smoother
            nan = {k: np.full((1, 2, *tail), np.nan, np.float32) for k, tail in
                   (("global_orient", (3,)), ("hand_pose", (P,)), ("betas", (10,)), ("transl", (3,)),
                    ("joints", (21, 3)))}  # fmt: skip
            self._smoother.smooth_batch(nan, np.array([span.t_last_us * 1e-6]), np.zeros((1, 2), bool))

        def empty(*tail: int, dtype: type = np.float32) -> np.ndarray:
            return np.zeros((0, *tail), dtype)

        return TrackBatch(
            t_us=empty(dtype=np.int64), index=empty(dtype=np.int64), valid=empty(dtype=np.bool_),
            num_events=empty(dtype=np.int64), global_orient=empty(2, 3), hand_pose=empty(2, P),
            betas=empty(2, 10), transl=empty(2, 3), joints=empty(2, 21, 3), joints_2d=empty(2, 21, 2),
            present=empty(2, dtype=np.bool_), presence_prob=empty(2), gap=span,
        )  # fmt: skip

    def process(self, wb: WindowBatch | NoDataSpan) -> TrackBatch:
        """Run one :class:`WindowBatch` through representation, network, presence and smoothing (a
        :class:`NoDataSpan` gives an empty batch with ``gap`` set)."""
        import torch

        if isinstance(wb, NoDataSpan):
            return self._no_data(wb)

        B = len(wb)
        num = (wb.ends - wb.starts).astype(np.int64)
        first_t = wb.t[np.minimum(wb.starts, max(len(wb.t) - 1, 0))] if len(wb.t) else np.zeros(B, np.int64)
        last_t = wb.t[np.clip(wb.ends - 1, 0, max(len(wb.t) - 1, 0))] if len(wb.t) else np.zeros(B, np.int64)
        big = np.iinfo(np.int64).max
        span = np.where(num > 0, wb.t_end_us - first_t, big)
        age = np.where(num > 0, wb.t_end_us - last_t, big)
        valid = (
            (num >= max(self.min_valid_events, 1))
            & (span <= self.max_span_us)
            & (age <= self.max_event_age_us)
        )
        rows = np.flatnonzero(valid)
        seed = (self.seed * 1_000_003 + wb.first_index // self.batch_size) % (1 << 31)
        self._batch_no += 1

        P = None
        outs: dict[str, np.ndarray] = {}
        seg = None
        inputs = None
        if len(rows):
            t0 = time.perf_counter()
            inputs = self._encode(wb, rows, seed)
            t1 = time.perf_counter()
            self.timings["event_cloud"] += t1 - t0
            with torch.inference_mode():
                res = self.net(torch.from_numpy(inputs).to(self.device))
                outs = {
                    k: res[k].float().cpu().numpy()
                    for k in ("presence_logit", "joints", "vertices", *_PARAM_KEYS)
                    if k in res
                }
                if "seg_logits" in res and self.keep_points_every:
                    seg = res["seg_logits"].argmax(-1).cpu().numpy()
            self.timings["network"] += time.perf_counter() - t1
            P = outs["hand_pose"].shape[-1]
        t0 = time.perf_counter()
        P = P or self._num_pca
        self._num_pca = P

        def full(key: str, tail: tuple[int, ...]) -> np.ndarray:
            arr = np.full((B, 2, *tail), np.nan, np.float32)
            if len(rows):
                arr[rows] = outs[key]
            return arr

        params = {
            "global_orient": full("global_orient", (3,)),
            "hand_pose": full("hand_pose", (P,)),
            "betas": full("betas", (10,)),
            "transl": full("transl", (3,)),
            "joints": full("joints", (21, 3)),
        }
        prob = np.zeros((B, 2), np.float32)
        if len(rows):
            prob[rows] = 1.0 / (
                1.0 + np.exp(-np.clip(outs["presence_logit"].astype(np.float64), -60.0, 60.0))
            )
        present = self._hysteresis(prob, valid)
        active = present & valid[:, None]
        if self.smoothing.method != "none":
            params = self._smoother.smooth_batch(params, wb.t_end_us * 1e-6, active)
        self.timings["filter"] += time.perf_counter() - t0

        vertices = None
        if self.compute_vertices:
            t0 = time.perf_counter()
            if self.smoothing.method == "none" and "vertices" in outs:
                vertices = full("vertices", outs["vertices"].shape[-2:])
            else:
                sel = np.flatnonzero((wb.first_index + np.arange(B)) % self.compute_vertices == 0)
                vertices = np.full((B, 2, 778, 3), np.nan, np.float32)
                if len(sel):
                    part = self._vertices({k: v[sel] for k, v in params.items()})
                    if part.shape[2] != vertices.shape[2]:
                        vertices = np.full((B, 2, *part.shape[2:]), np.nan, np.float32)
                    vertices[sel] = part
            self.timings["hand_model"] += time.perf_counter() - t0

        points: dict[int, np.ndarray] = {}
        if self.keep_points_every and inputs is not None and self.representation["name"] != "lnes":
            W, H = self.training_camera.width, self.training_camera.height
            for j, r in enumerate(rows):
                k = wb.first_index + int(r)
                if k % self.keep_points_every:
                    continue
                pts = inputs[j]
                px = np.clip(np.floor((pts[:, 0] + 1) * W / 2 + 1e-3), 0, W - 1)
                py = np.clip(np.floor((pts[:, 1] + 1) * H / 2 + 1e-3), 0, H - 1)
                pol = np.where(pts[:, 3] >= pts[:, 4], 1, -1) if pts.shape[1] == 5 else np.sign(pts[:, 3])
                cls = seg[j] if seg is not None else np.full(len(pts), -1)
                points[k] = np.stack([px, py, pol, cls], axis=1).astype(np.int32)

        window_xy = window_offsets = None
        if self.keep_window_events:
            counts = np.where(valid, num, 0)
            window_offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
            idx = np.repeat(wb.starts - window_offsets[:-1], counts) + np.arange(window_offsets[-1])
            window_xy = np.stack([wb.x[idx], wb.y[idx]], axis=1).astype(np.uint16)

        rec = self.recording_camera or self.training_camera
        joints_2d = rec.project(params["joints"]).astype(np.float32)
        return TrackBatch(
            t_us=wb.t_end_us.astype(np.int64),
            index=wb.first_index + np.arange(B, dtype=np.int64),
            valid=valid,
            num_events=num,
            global_orient=params["global_orient"],
            hand_pose=params["hand_pose"],
            betas=params["betas"],
            transl=params["transl"],
            joints=params["joints"],
            joints_2d=joints_2d,
            present=present,
            presence_prob=prob,
            vertices=vertices,
            points=points,
            window_xy=window_xy,
            window_offsets=window_offsets,
        )

    _num_pca: int = 6

    def _hysteresis(self, prob: np.ndarray, valid: np.ndarray) -> np.ndarray:
        """Vectorised two-threshold presence over a batch, carrying the state across batches."""
        B = len(prob)
        on, off = np.asarray(self.presence_on), np.asarray(self.presence_off)  # () or (2,): per hand
        code = np.where(prob >= on, 1, np.where(prob <= off, 0, -1))
        code[~valid] = 0
        code = np.concatenate([self._presence_state[None].astype(np.int64), code], axis=0)  # (B+1, 2)
        idx = np.where(code >= 0, np.arange(B + 1)[:, None], 0)
        idx = np.maximum.accumulate(idx, axis=0)
        state = np.take_along_axis(code, idx, axis=0)[1:].astype(bool)
        if B:
            self._presence_state = state[-1].copy()
        return state

    def _vertices(self, params: Mapping[str, np.ndarray]) -> np.ndarray:
        """Meshes ``(B,2,V,3)`` from the (smoothed) MANO parameters through ``ev2hands.hands``."""
        import torch

        P = params["hand_pose"].shape[-1]
        if self._hand_models is None or self._hand_models[0].num_pca_comps != P:
            self._hand_models = [_hand_model(side, P) for side in ("left", "right")]
        out = []
        with torch.inference_mode():
            for h, model in enumerate(self._hand_models):
                args = [
                    torch.from_numpy(np.nan_to_num(params[k][:, h]).astype(np.float32)) for k in _PARAM_KEYS
                ]
                out.append(model(*args).vertices.numpy())
        verts = np.stack(out, axis=1)
        bad = ~np.all(np.isfinite(params["transl"]), axis=-1)
        verts[bad] = np.nan
        return verts

    def timing_report(self) -> dict[str, float]:
        """Seconds spent per stage since construction (see :data:`STAGES`)."""
        return dict(self.timings)


def batch_field_names() -> list[str]:
    """Names of the per-step array fields of :class:`TrackBatch` (for exporters)."""
    skip = ("vertices", "points", "gap", "window_xy", "window_offsets")
    return [f.name for f in fields(TrackBatch) if f.name not in skip]
