"""Simulation pipeline of one sequence: adaptive sub-frames → render → Bayer RGGB → log → ESIM + labels.

``simulate_sequence`` streams the sequence in chunks of ``sampling.chunk_us`` (bounded memory; the writer
consumes :func:`iter_sequence` directly). For each chunk the sub-frame times are chosen by
:func:`ev2hands.synth.render.sampling.adaptive_sample_times` on the exact projected motion of every moving
vertex (hands with their vertex noise, forearms, distractors) and on the light drift; each sub-frame is
rendered (linear RGB + label map from per-face object ids), mosaiced (RGGB), turned into ``log(I + 1e-4)`` and
fed to the stateful :class:`~ev2hands.synth.sensor.esim.EventSimulator` together with its label map, so every
event carries the label of its pixel at (the nearer sub-frame to) its own timestamp.

The ground truth is the motion itself sampled on a uniform ``gt_rate_hz`` grid (default 1 kHz) and pushed
through the same hand models that produced the rendered meshes: the rendered pose *is* the GT pose (no
6-PCA truncation, no jitter between GT and render).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import numpy as np

from ev2hands.synth.render.camera import PinholeCamera
from ev2hands.synth.render.sampling import adaptive_sample_times, jittered_grid
from ev2hands.synth.render.scene import FrameGeometry, Scene, SceneConfig

__all__ = [
    "EsimConfig",
    "SamplingConfig",
    "SequenceChunk",
    "SequenceResult",
    "build_scene",
    "hand_models_from_config",
    "iter_sequence",
    "load_hand_models",
    "simulate_sequence",
]

#: Sub-frames rendered between two event-count checks of ``stop_after_events``.
STOP_BATCH = 4
_GRID_SPAWN_KEY = 0x6A17
"""Spawn-key suffix of the sub-frame grid jitter stream (independent of the scene and simulator seeds)."""

GT_KEYS = ("joints", "present", "global_orient", "hand_pose", "betas", "transl")


def _from_mapping(cls: type, values: Any, name: str) -> Any:
    if isinstance(values, cls):
        return values
    values = dict(values or {})
    known = set(cls.__dataclass_fields__)
    unknown = sorted(set(values) - known)
    if unknown:
        raise ValueError(f"{name} config: unknown keys {unknown}; valid keys are {sorted(known)}")
    return cls(**values)


@dataclass(frozen=True)
class EsimConfig:
    """Event simulator settings (:class:`~ev2hands.synth.sensor.esim.EventSimulator`); ε = ``log_eps``."""

    threshold_pos: float = 0.4
    threshold_neg: float = 0.4
    refractory_us: int = 0
    threshold_sigma: float = 0.0
    shot_noise_hz: float = 0.0
    leak_hz: float = 0.0
    log_eps: float = 1e-4
    cutoff_hz: float = 0.0
    cutoff_min_fraction: float = 0.05
    flicker_hz: float = 0.0
    flicker_depth: float = 0.0
    flicker_phase: float = 0.0
    hot_pixel_fraction: float = 0.0
    hot_pixel_rate_hz: float = 0.0
    refractory_noise: bool = False
    noise_label: int | None = None

    @classmethod
    def from_dict(cls, values: Any) -> EsimConfig:
        return _from_mapping(cls, values, "esim")

    def simulator_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of :class:`~ev2hands.synth.sensor.esim.EventSimulator` (all but the seed)."""
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


@dataclass(frozen=True)
class SamplingConfig:
    """Adaptive sub-frame sampling bounds and the streaming chunk length (µs)."""

    max_px: float = 0.5
    min_step_us: int = 10
    max_step_us: int = 5000
    max_log_brightness_step: float = 0.05
    chunk_us: int = 20_000
    esim_batch: int = 16
    grid_jitter: float = 0.0
    """0–1: jitter of the starting sub-frame grid and of the chunk bounds (fractions of a step), drawn per
    sequence; 0 = the fixed 5 ms / 20 ms lattice (which shows as a 200/400 Hz line in the event-rate
    spectrum, docs/sim_to_real.md). Not in conf/generate.yaml, so set it with ``+sampling.grid_jitter=1``."""

    @classmethod
    def from_dict(cls, values: Any) -> SamplingConfig:
        return _from_mapping(cls, values, "sampling")


@dataclass(frozen=True, eq=False)
class SequenceChunk:
    """One streamed piece: ``events`` (x,y,t,p,label, sorted), GT samples ``gt_t (T,)`` + ``gt``."""

    events: np.ndarray
    gt_t: np.ndarray
    gt: dict[str, np.ndarray]
    subframe_t: np.ndarray


@dataclass(frozen=True, eq=False)
class SequenceResult:
    """A simulated sequence: ``events`` structured array (x, y, t µs, p ±1, label), GT dict and stats.

    ``gt`` keys: ``t_us (T,)`` int64, ``joints (T,2,21,3)``, ``present (T,2)``, ``global_orient (T,2,3)``,
    ``hand_pose (T,2,P)``, ``betas (T,2,10)``, ``transl (T,2,3)`` (metres, camera frame, [left, right]).
    """

    events: np.ndarray
    gt: dict[str, np.ndarray]
    stats: dict[str, Any] = field(default_factory=dict)
    subframe_t: np.ndarray | None = None


@lru_cache(maxsize=8)
def load_hand_models(
    num_pca_comps: int, flat_hand_mean: bool = False, model_path: str | None = None
) -> tuple[Any, Any]:
    """``(left, right)`` hand models from ``ev2hands.hands.layer.load_hand_model``.

    ``model_path=None`` follows ``load_hand_model``: ``EV2HANDS_MANO_DIR`` if set, else the embedded stand-in.
    """
    from ev2hands.hands.layer import load_hand_model

    return tuple(  # type: ignore[return-value]
        load_hand_model(
            side, model_path, num_pca_comps=int(num_pca_comps), flat_hand_mean=bool(flat_hand_mean)
        ).eval()
        for side in ("left", "right")
    )


def hand_models_from_config(hand_model: dict[str, Any]) -> tuple[Any, Any]:
    """:func:`load_hand_models` from a ``hand_model`` config node (``num_pca_comps``, ``flat_hand_mean``,
    ``model_path``)."""
    return load_hand_models(
        int(hand_model["num_pca_comps"]),
        bool(hand_model.get("flat_hand_mean", False)),
        hand_model.get("model_path"),
    )


def _seed_sequence(seed: int | np.random.SeedSequence) -> np.random.SeedSequence:
    """A fresh SeedSequence (copies a given one, so spawning never depends on earlier spawns)."""
    if isinstance(seed, np.random.SeedSequence):
        return np.random.SeedSequence(seed.entropy, spawn_key=seed.spawn_key, pool_size=seed.pool_size)
    return np.random.SeedSequence(int(seed))


def build_scene(
    motion: Any,
    subject: Any,
    scene_cfg: SceneConfig | dict[str, Any] | None,
    camera: PinholeCamera,
    seed: int | np.random.SeedSequence,
    models: tuple[Any, Any] | None = None,
) -> tuple[Scene, int]:
    """The scene of a sequence and its simulator seed, exactly as :func:`iter_sequence` derives them."""
    scene_cfg = SceneConfig.from_dict(scene_cfg) if not isinstance(scene_cfg, SceneConfig) else scene_cfg
    if models is None:
        models = load_hand_models(int(motion.num_pca_comps), False)
    scene_ss, esim_ss = _seed_sequence(seed).spawn(2)
    scene = Scene(motion, models, camera, scene_cfg, np.random.default_rng(scene_ss), subject.skin_albedo)
    return scene, int(esim_ss.generate_state(1)[0])


def _gt_fields(models: Any, motion: Any, t_us: np.ndarray) -> dict[str, np.ndarray]:
    from ev2hands.synth.motion.motion import hand_meshes

    hm = motion.sample(t_us)
    _, joints = hand_meshes(models, hm.global_orient, hm.hand_pose, hm.betas, hm.transl, hm.present, 0.0)
    return {
        "joints": joints.astype(np.float32),
        "present": hm.present.astype(bool),
        "global_orient": hm.global_orient.astype(np.float32),
        "hand_pose": hm.hand_pose.astype(np.float32),
        "betas": hm.betas.astype(np.float32),
        "transl": hm.transl.astype(np.float32),
    }


class _GeometryCache:
    """Remembers the geometry computed while sampling so the accepted sub-frames are not recomputed."""

    def __init__(self, scene: Scene) -> None:
        self.scene = scene
        self.batches: list[FrameGeometry] = []
        self.where: dict[int, tuple[int, int]] = {}

    def track(self, t_us: np.ndarray) -> np.ndarray:
        uv, geo = self.scene.track_pixels(t_us)
        k = len(self.batches)
        self.batches.append(geo)
        for i, t in enumerate(t_us.tolist()):
            self.where[t] = (k, i)
        return uv

    def get(self, t: int) -> tuple[FrameGeometry, int]:
        k, i = self.where[int(t)]
        return self.batches[k], i


def iter_sequence(
    motion: Any,
    subject: Any,
    scene_cfg: SceneConfig | dict[str, Any] | None,
    camera: PinholeCamera,
    esim_cfg: EsimConfig | dict[str, Any] | None,
    seed: int | np.random.SeedSequence,
    *,
    sampling_cfg: SamplingConfig | dict[str, Any] | None = None,
    models: tuple[Any, Any] | None = None,
    gt_rate_hz: float = 1000.0,
    time_scale: float | None = None,
    stats: dict[str, Any] | None = None,
    progress: Callable[[int], None] | None = None,
    gt_at_once: bool = False,
    stop_after_events: int = 0,
) -> Iterator[SequenceChunk]:
    """Stream one sequence as :class:`SequenceChunk` s (times local to the sequence, starting at 0).

    ``subject`` needs ``skin_albedo`` (3,) linear RGB. ``seed`` (int or SeedSequence) seeds every random
    draw of the scene and the simulator noise. ``time_scale`` (if given) replays the motion that many times
    slower (``1/33.3`` = official Ev2Hands-S compression). ``stats`` (a dict) is filled while streaming;
    ``progress(delta_us)`` is called after every chunk. ``gt_at_once``: the GT of the whole sequence is
    computed in one hand-model pass before the first chunk. ``stop_after_events`` (> 0): the sequence ends
    early, at the last sub-frame of the first batch of :data:`STOP_BATCH` sub-frames that brings it to that
    many events (``stats["end_us"]``: where it ended; the GT then includes that time).
    """
    from ev2hands.synth.render.color import bayer_mosaic_rggb, log_intensity
    from ev2hands.synth.sensor.esim import EventSimulator

    if gt_rate_hz < 1000.0:
        raise ValueError(f"gt_rate_hz must be >= 1000 Hz, got {gt_rate_hz}")
    scene_cfg = SceneConfig.from_dict(scene_cfg) if not isinstance(scene_cfg, SceneConfig) else scene_cfg
    esim_cfg = EsimConfig.from_dict(esim_cfg)
    sampling_cfg = SamplingConfig.from_dict(sampling_cfg)
    if time_scale is not None and float(time_scale) != float(getattr(motion, "time_scale", 1.0)):
        motion = motion.with_time_scale(float(time_scale))
    if models is None:
        models = load_hand_models(int(motion.num_pca_comps), False)
    duration = int(motion.duration_us)
    if duration <= 0:
        raise ValueError(f"motion {motion!r}: duration must be > 0 µs")

    scene, esim_seed = build_scene(motion, subject, scene_cfg, camera, seed, models)
    sim = EventSimulator(camera.height, camera.width, seed=esim_seed, **esim_cfg.simulator_kwargs())
    stats = stats if stats is not None else {}
    stats.update(
        num_subframes=0,
        num_unresolved=0,
        max_disp_px=0.0,
        num_events=0,
        render_s=0.0,
        esim_s=0.0,
        sampling_s=0.0,
        background=scene.background_kind,
        num_distractors=len(scene.distractors),
    )
    gt_all = motion.timestamps(gt_rate_hz)
    gt_whole = _gt_fields(models, motion, gt_all) if gt_at_once and gt_all.size else None
    grid_rng = None
    if sampling_cfg.grid_jitter > 0.0:  # its own stream: the scene and sensor draws stay as without jitter
        root = _seed_sequence(seed)
        grid_rng = np.random.default_rng(
            np.random.SeedSequence(root.entropy, spawn_key=(*root.spawn_key, _GRID_SPAWN_KEY))
        )
        bounds = jittered_grid(0, duration, sampling_cfg.chunk_us, sampling_cfg.grid_jitter, grid_rng)
    else:
        bounds = np.unique(np.append(np.arange(0, duration, sampling_cfg.chunk_us, dtype=np.int64), duration))

    blur_px = float(scene_cfg.optical_blur_px)

    def to_log(rgb: np.ndarray) -> np.ndarray:
        if blur_px > 0.0:
            from scipy.ndimage import gaussian_filter

            rgb = gaussian_filter(rgb, sigma=(blur_px, blur_px, 0.0), mode="nearest")
        return log_intensity(bayer_mosaic_rggb(rgb), eps=esim_cfg.log_eps)

    started = False
    for a, b in zip(bounds[:-1].tolist(), bounds[1:].tolist()):
        t0 = time.perf_counter()
        cache = _GeometryCache(scene)
        res = adaptive_sample_times(
            cache.track,
            a,
            b,
            max_px=sampling_cfg.max_px,
            min_step_us=sampling_cfg.min_step_us,
            max_step_us=sampling_cfg.max_step_us,
            brightness=scene.lights.brightness if scene_cfg.light_drift else None,
            max_log_brightness_step=sampling_cfg.max_log_brightness_step,
            grid_jitter=sampling_cfg.grid_jitter,
            rng=grid_rng,
        )
        stats["sampling_s"] += time.perf_counter() - t0
        stats["num_unresolved"] += res.num_unresolved
        if res.max_disp_px.size:
            stats["max_disp_px"] = max(stats["max_disp_px"], float(res.max_disp_px.max()))
        times = res.t_us if not started else res.t_us[1:]
        chunks: list[np.ndarray] = []
        batch_size = sampling_cfg.esim_batch
        if stop_after_events:
            batch_size = min(batch_size, STOP_BATCH)
        stop_at: int | None = None
        for start in range(0, len(times), batch_size):
            batch_t = times[start : start + batch_size]
            t1 = time.perf_counter()
            logs, labels = [], []
            for t in batch_t.tolist():
                geo, i = cache.get(t)
                render = scene.render(geo, i)
                logs.append(to_log(render.rgb))
                labels.append(render.label)
            t2 = time.perf_counter()
            stats["render_s"] += t2 - t1
            if not started:
                sim.reset(logs[0], int(batch_t[0]), labels=labels[0])
                started = True
                logs, labels, batch_t = logs[1:], labels[1:], batch_t[1:]
            if len(batch_t):
                chunks.append(sim.step_many(np.stack(logs), batch_t, np.stack(labels)))
            stats["esim_s"] += time.perf_counter() - t2
            if (
                stop_after_events
                and len(batch_t)
                and stats["num_events"] + sum(c.size for c in chunks) >= stop_after_events
            ):
                stop_at = start + batch_size
                break
        if stop_at is not None:
            times = times[:stop_at]
            b = int(times[-1])
        stats["num_subframes"] += len(times)
        events = np.concatenate(chunks) if chunks else _empty_events()
        stats["num_events"] += int(events.size)
        last = b == duration or stop_at is not None
        keep = (gt_all >= a) & ((gt_all < b) | (last & (gt_all <= b)))
        gt_t = gt_all[keep]
        if gt_whole is not None:
            gt = {k: v[keep] for k, v in gt_whole.items()} if gt_t.size else {}
        else:
            gt = _gt_fields(models, motion, gt_t) if gt_t.size else {}
        stats["end_us"] = b
        if progress is not None:
            progress(b - a)
        yield SequenceChunk(events=events, gt_t=gt_t, gt=gt, subframe_t=times)
        if stop_at is not None:
            return


def _empty_events() -> np.ndarray:
    from ev2hands.synth.sensor.esim import LABELED_EVENT_DTYPE

    return np.zeros(0, dtype=LABELED_EVENT_DTYPE)


def simulate_sequence(
    motion: Any,
    subject: Any,
    scene_cfg: SceneConfig | dict[str, Any] | None,
    camera: PinholeCamera,
    esim_cfg: EsimConfig | dict[str, Any] | None,
    seed: int | np.random.SeedSequence,
    **kwargs: Any,
) -> SequenceResult:
    """Simulate a whole sequence in memory (see :func:`iter_sequence` for the arguments and streaming)."""
    stats: dict[str, Any] = {}
    t_start = time.perf_counter()
    events, gt_t, sub_t = [], [], []
    gt: dict[str, list[np.ndarray]] = {k: [] for k in GT_KEYS}
    for chunk in iter_sequence(motion, subject, scene_cfg, camera, esim_cfg, seed, stats=stats, **kwargs):
        events.append(chunk.events)
        sub_t.append(chunk.subframe_t)
        if chunk.gt_t.size:
            gt_t.append(chunk.gt_t)
            for k in GT_KEYS:
                gt[k].append(chunk.gt[k])
    stats["wall_s"] = time.perf_counter() - t_start
    gt_out = {"t_us": np.concatenate(gt_t)}
    gt_out.update({k: np.concatenate(v) for k, v in gt.items()})
    return SequenceResult(
        events=np.concatenate(events) if events else _empty_events(),
        gt=gt_out,
        stats=stats,
        subframe_t=np.concatenate(sub_t),
    )
