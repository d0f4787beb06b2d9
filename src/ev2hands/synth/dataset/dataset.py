"""Dataset planning, shard generation (resumable, deterministic) and the manifest merge step.

Everything here takes a plain mapping (the resolved Hydra config as a dict), so it can be used without Hydra.

* :func:`plan_dataset` turns the config into shards of sequence specs (action, subject, duration, seeds).
  Every random draw of a sequence descends from ``SeedSequence((seed, shard_index, sequence_index))``.
* :func:`generate_shard` writes one shard under ``.<name>.tmp`` and renames it when complete (after its
  sidecar record with the sha256 exists).
* :func:`prepare_output_dir` implements the recovery rules: stale ``.<name>.tmp`` files of the shards this
  job owns are deleted and redone; a finished shard whose sha256 and config fingerprint match its record is
  skipped; an ``.h5`` that is not part of the plan, has no record, or fails its checksum → DatasetStateError
  unless ``overwrite=True`` (then it is deleted and regenerated).
* :func:`write_dataset_manifest` merges the shard records into ``manifest.json`` (one writer, under a lock).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ev2hands.synth.dataset.manifest import (
    DIR_LOCK_NAME,
    MANIFEST_NAME,
    DatasetStateError,
    file_lock,
    file_sha256,
    read_shard_record,
    shard_lock_path,
    shard_record_path,
    stale_files,
    write_manifest,
)

__all__ = [
    "RUNTIME_KEYS",
    "SPLITS",
    "SequenceSpec",
    "ShardSpec",
    "build_camera",
    "build_motion",
    "config_fingerprint",
    "dataset_config",
    "generate_dataset",
    "generate_shard",
    "plan_dataset",
    "prepare_output_dir",
    "write_dataset_manifest",
]

log = logging.getLogger(__name__)

SPLITS = ("train", "val", "test")
#: Config keys that change how a run executes but not what it produces (excluded from the fingerprint).
RUNTIME_KEYS = ("output_dir", "shard", "stage", "overwrite", "progress", "hydra")


@dataclass(frozen=True)
class SequenceSpec:
    """One planned sequence. ``seed_key`` = ``(seed, shard_index, index_in_shard)`` for SeedSequence."""

    split: str
    action: str
    action_index: int
    subject_id: int
    duration_s: float
    seed_key: tuple[int, int, int]
    source_index: int = -1
    min_events: int = 0

    def seed_sequences(self) -> tuple[np.random.SeedSequence, np.random.SeedSequence]:
        """(motion, scene+simulator) seed sequences."""
        motion_ss, sim_ss = np.random.SeedSequence(self.seed_key).spawn(2)
        return motion_ss, sim_ss

    def variety_seed_sequence(self) -> np.random.SeedSequence:
        """Seed of the per-sequence scene variety (a fourth child: the other draws unchanged)."""
        return np.random.SeedSequence(self.seed_key).spawn(4)[3]

    def sensor_seed_sequence(self) -> np.random.SeedSequence:
        """Seed of the per-sequence sensor randomisation (a third child: motion and scene draws unchanged)."""
        return np.random.SeedSequence(self.seed_key).spawn(3)[2]

    @property
    def motion_seed(self) -> int:
        return int(self.seed_sequences()[0].generate_state(1)[0])


@dataclass(frozen=True)
class ShardSpec:
    """A planned shard: global ``index``, file ``name`` (``<split>-NNNNN.h5``) and its sequences."""

    index: int
    name: str
    split: str
    sequences: tuple[SequenceSpec, ...]

    @property
    def duration_us(self) -> int:
        return int(sum(round(s.duration_s * 1e6) for s in self.sequences))


def dataset_config(cfg: dict[str, Any]) -> dict[str, Any]:
    """The part of the config that determines the generated data (runtime keys removed)."""
    return {k: v for k, v in cfg.items() if k not in RUNTIME_KEYS}


def config_fingerprint(cfg: dict[str, Any]) -> str:
    """sha256 of the canonical JSON of :func:`dataset_config`."""
    text = json.dumps(dataset_config(cfg), sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def _actions(cfg: dict[str, Any]) -> list[str]:
    from ev2hands.synth.motion.actions import ACTIONS

    motion = cfg.get("motion", {})
    if motion.get("source", "procedural") == "interhand":
        return ["interhand"]
    actions = list(motion.get("actions") or ACTIONS)
    unknown = [a for a in actions if a not in ACTIONS]
    if unknown:
        raise ValueError(f"motion.actions: unknown action(s) {unknown}; valid actions: {', '.join(ACTIONS)}")
    if not actions:
        raise ValueError("motion.actions must not be empty")
    return actions


def plan_dataset(cfg: dict[str, Any]) -> list[ShardSpec]:
    """Deterministic list of shards (train, then val, then test) for the config."""
    if cfg.get("sensor") is not None:
        from ev2hands.synth.sensor.config import validate_sensor_config

        validate_sensor_config(cfg["sensor"])
    if cfg.get("variety"):
        from ev2hands.synth.motion.variety import draw_variety

        draw_variety(variety_config(cfg), 0)  # checks keys and ranges
    size = cfg["size"]
    seed = int(cfg["seed"])
    actions = _actions(cfg)
    per_shard = int(size["sequences_per_shard"])
    if per_shard < 1:
        raise ValueError(f"size.sequences_per_shard must be >= 1, got {per_shard}")
    interhand = cfg.get("motion", {}).get("source", "procedural") == "interhand"
    shards: list[ShardSpec] = []
    for split in SPLITS:
        spec = size["splits"].get(split)
        if spec is None:
            continue
        count = int(spec["num_sequences"])
        duration = float(spec["duration_s"])
        if count < 0 or not duration > 0:
            raise ValueError(f"size.splits.{split}: num_sequences >= 0 and duration_s > 0 required")
        if interhand:
            subjects = [-1] * count
        else:
            from ev2hands.synth.motion.subjects import make_subjects

            num_subjects = max(1, int(spec.get("num_subjects", 1)))
            subjects = [s.id for s in make_subjects(split, num_subjects, seed=seed)]
        offset = int(spec.get("action_offset", 0))
        min_events = int(spec.get("min_events", 0) or 0)
        if min_events < 0:
            raise ValueError(f"size.splits.{split}.min_events must be >= 0, got {min_events}")
        for first in range(0, count, per_shard):
            index = len(shards)
            seqs = []
            for j, i in enumerate(range(first, min(first + per_shard, count))):
                action_index = (i + offset) % len(actions)
                seqs.append(
                    SequenceSpec(
                        split=split,
                        action=actions[action_index],
                        action_index=action_index,
                        subject_id=subjects[i % len(subjects)] if not interhand else -1,
                        duration_s=duration,
                        seed_key=(seed, index, j),
                        source_index=i if interhand else -1,
                        min_events=min_events,
                    )
                )
            shards.append(ShardSpec(index, f"{split}-{first // per_shard:05d}.h5", split, tuple(seqs)))
    if not shards:
        raise ValueError("size.splits: the plan contains no shard")
    return shards


def build_camera(cfg: dict[str, Any]) -> Any:
    """PinholeCamera from ``camera`` (preset davis346 | davis240 | custom: width/height + vfov or fx..cy)."""
    from ev2hands.synth.render.camera import PinholeCamera

    cam = dict(cfg.get("camera") or {})
    preset = cam.get("preset", "davis346")
    if preset == "davis346":
        return PinholeCamera.davis346()
    if preset == "davis240":
        return PinholeCamera.davis240()
    if preset != "custom":
        raise ValueError(f"camera.preset must be davis346, davis240 or custom, got {preset!r}")
    if cam.get("width") is None or cam.get("height") is None:
        raise ValueError("camera.preset=custom needs camera.width and camera.height")
    if cam.get("fx") is not None:
        return PinholeCamera(
            int(cam["width"]),
            int(cam["height"]),
            float(cam["fx"]),
            float(cam.get("fy") or cam["fx"]),
            float(cam.get("cx") or cam["width"] / 2),
            float(cam.get("cy") or cam["height"] / 2),
        )
    return PinholeCamera.from_vfov(int(cam["width"]), int(cam["height"]), float(cam.get("vfov_deg", 30.0)))


_INTERHAND_CACHE: dict[tuple[Any, ...], list[Any]] = {}


def _interhand_sequences(cfg: dict[str, Any], split: str, models: Any = None) -> list[Any]:
    """All InterHand2.6M sequences of ``split`` (every capture × camera, or ``motion.cameras``), cached."""
    from ev2hands.synth.motion import interhand

    motion = cfg["motion"]
    root = cfg.get("interhand_dir") or motion.get("interhand_dir")
    if not root:
        raise ValueError(
            "motion=interhand needs interhand_dir=<folder with InterHand2.6M_<split>_MANO_NeuralAnnot.json>"
        )
    root = Path(str(root)).expanduser()
    num_pca = int(cfg["hand_model"]["num_pca_comps"])
    key = (str(root), split, num_pca, str(motion.get("cameras")))
    if key not in _INTERHAND_CACHE:
        mano_path = root / f"InterHand2.6M_{split}_MANO_NeuralAnnot.json"
        cam_path = root / f"InterHand2.6M_{split}_camera.json"
        data_path = root / f"InterHand2.6M_{split}_data.json"
        for path in (mano_path, cam_path):
            if not path.is_file():
                raise ValueError(f"interhand_dir: missing {path}")
        captures = interhand.load_interhand_mano(mano_path)
        cameras = interhand.load_interhand_cameras(cam_path)
        wanted = motion.get("cameras")
        seqs: list[Any] = []
        for capture_id in sorted(captures, key=str):
            for camera_id in sorted(cameras.get(capture_id, {}), key=str):
                if wanted is not None and str(camera_id) not in {str(c) for c in wanted}:
                    continue
                seqs.extend(
                    interhand.interhand_sequences(
                        captures,
                        cameras,
                        capture_id,
                        camera_id,
                        models=models,
                        num_pca_comps=num_pca,
                        data_json=data_path if data_path.is_file() else None,
                    )
                )
        _INTERHAND_CACHE[key] = seqs
    seqs = _INTERHAND_CACHE[key]
    if not seqs:
        raise ValueError(f"interhand_dir {root}: no {split} sequences found")
    return seqs


def build_motion(cfg: dict[str, Any], seq: SequenceSpec, models: Any) -> Any:
    """The MotionSequence of a planned sequence (procedural action or an InterHand2.6M capture).

    ``seq.duration_s`` is the *stamped* (recorded) length for both sources: with ``time_scale`` s < 1 a
    procedural sequence performs ``duration_s / s`` seconds of motion, and an InterHand2.6M sequence is cut
    after ``duration_s / s`` seconds of capture (it may be shorter than ``duration_s`` if the capture is).
    """
    time_scale = float(cfg.get("time_scale", 1.0))
    if not np.isfinite(time_scale) or time_scale <= 0:
        raise ValueError(f"time_scale: expected a finite positive factor, got {time_scale}")
    num_pca = int(cfg["hand_model"]["num_pca_comps"])
    if cfg.get("motion", {}).get("source", "procedural") == "interhand":
        seqs = _interhand_sequences(cfg, seq.split, models)
        motion = seqs[seq.source_index % len(seqs)]
        if time_scale != motion.time_scale:
            motion = motion.with_time_scale(time_scale)
        return _truncated(motion, seq.duration_s) if seq.duration_s * 1e6 < motion.duration_us else motion
    from ev2hands.synth.motion.actions import make_action
    from ev2hands.synth.motion.subjects import make_subject

    subject = make_subject(seq.subject_id, seed=int(cfg["seed"]))
    params = dict((cfg.get("motion", {}).get("params") or {}).get(seq.action) or {})
    varied = variety_enabled(cfg)
    variety = variety_config(cfg)
    prior = None
    if varied:
        from ev2hands.synth.motion.variety import draw_variety

        if draw_variety(variety, seq.variety_seed_sequence())["prior"]:
            prior = dict(variety.get("prior") or {})
    motion = make_action(
        seq.action,
        seq.duration_s / time_scale,
        subject,
        seq.motion_seed,
        models=models,
        num_pca_comps=num_pca,
        time_scale=time_scale,
        prior=prior,
        **params,
    )
    if varied:
        from ev2hands.synth.motion.variety import apply_variety

        motion = apply_variety(motion, variety, seq.variety_seed_sequence(), models)
    return motion


def variety_enabled(cfg: dict[str, Any]) -> bool:
    """Whether procedural sequences get the scene variety of ``cfg.variety``. ``enabled: null`` = the size's
    ``variety`` (``true``/``false``, or a mapping = on with those keys overriding ``cfg.variety``), else auto:
    on, except with ``sensor=ideal``, which reproduces the generator's earlier output."""
    variety = cfg.get("variety")
    if not variety:
        return False
    enabled = variety.get("enabled")
    if enabled is None:
        enabled = (cfg.get("size") or {}).get("variety")
        if isinstance(enabled, dict):
            enabled = True
    if enabled is None:
        return (cfg.get("sensor") or {}).get("name", "ideal") != "ideal"
    return bool(enabled)


def variety_config(cfg: dict[str, Any]) -> dict[str, Any]:
    """The ``variety`` settings in force: ``cfg.variety`` with the size's ``variety`` mapping (if it is one)
    merged over it (``prior`` merged key by key)."""
    variety = dict(cfg.get("variety") or {})
    size_variety = (cfg.get("size") or {}).get("variety")
    if isinstance(size_variety, dict):
        for key, value in size_variety.items():
            if key == "prior" and isinstance(value, dict):
                variety["prior"] = {**dict(variety.get("prior") or {}), **value}
            else:
                variety[key] = value
    return variety


def _truncated(motion: Any, duration_s: float) -> Any:
    """The first ``duration_s`` *stamped* seconds of a motion (a shallow copy, shorter native duration)."""
    import copy

    short = copy.copy(motion)
    short.native_duration_s = min(motion.native_duration_s, duration_s / motion.time_scale)
    return short


def _subject_for(cfg: dict[str, Any], seq: SequenceSpec, rng_key: np.random.SeedSequence) -> Any:
    from ev2hands.synth.motion.subjects import make_subject

    if seq.subject_id >= 0:
        return make_subject(seq.subject_id, seed=int(cfg["seed"]))

    @dataclass(frozen=True)
    class _Skin:
        skin_albedo: np.ndarray

    tone = np.random.default_rng(rng_key).uniform(0.1, 0.6)
    return _Skin(np.array([tone, tone * 0.75, tone * 0.6]))


def sequence_sensor_params(cfg: dict[str, Any], seq: SequenceSpec) -> dict[str, Any]:
    """The simulator parameters of one sequence: ``cfg.sensor`` with its per-sequence randomisation
    (:func:`ev2hands.synth.sensor.config.draw_sensor_params`); a config without ``sensor`` uses ``esim``."""
    from ev2hands.synth.dataset.pipeline import EsimConfig
    from ev2hands.synth.sensor.config import draw_sensor_params

    sensor = cfg.get("sensor")
    if sensor is None:
        return EsimConfig.from_dict(cfg.get("esim")).simulator_kwargs()
    return draw_sensor_params(sensor, seq.sensor_seed_sequence())


def prepare_output_dir(
    out: Path, plan: list[ShardSpec], todo: list[ShardSpec], cfg: dict[str, Any]
) -> list[ShardSpec]:
    """Apply the recovery rules (module docstring); returns the shards of ``todo`` that must be generated."""
    out.mkdir(parents=True, exist_ok=True)
    overwrite = bool(cfg.get("overwrite", False))
    fingerprint = config_fingerprint(cfg)
    planned = {s.name for s in plan}
    foreign = sorted(p.name for p in out.glob("*.h5") if p.name not in planned)
    if foreign:
        if not overwrite:
            raise DatasetStateError(
                f"output_dir {out} has .h5 files that are not in this dataset plan: {foreign[:5]} — "
                "use another output_dir or pass overwrite=true to delete them"
            )
        for name in foreign:
            log.warning("overwrite=true: deleting foreign shard %s", out / name)
            (out / name).unlink()
    pending = []
    for shard in todo:
        final = out / shard.name
        for stale in stale_files(final):  # safe: the caller holds this shard's lock
            log.warning("deleting %s left by a killed run (an unfinished shard is regenerated)", stale)
            stale.unlink(missing_ok=True)
        if not final.exists():
            pending.append(shard)
            continue
        record = read_shard_record(final)
        problem = None
        if record is None:
            problem = "has no shard record (.{name}.json), so it was not written by this generator run"
        elif record.get("config_sha256") != fingerprint:
            problem = "was generated with a different config/seed"
        elif file_sha256(final) != record.get("sha256"):
            problem = "fails its sha256 checksum (corrupt or modified)"
        if problem is None:
            log.info("shard %s is complete, skipping", shard.name)
            continue
        if not overwrite:
            raise DatasetStateError(
                f"{final} {problem.format(name=shard.name)}; pass overwrite=true to regenerate it"
            )
        log.warning("overwrite=true: regenerating %s (%s)", final, problem.format(name=shard.name))
        final.unlink()
        shard_record_path(final).unlink(missing_ok=True)
        pending.append(shard)
    return pending


def _config_yaml(cfg: dict[str, Any]) -> str:
    from omegaconf import OmegaConf

    return OmegaConf.to_yaml(OmegaConf.create(dataset_config(cfg)))


def generate_shard(
    cfg: dict[str, Any], shard: ShardSpec, out: Path, progress: Callable[[int], None] | None = None
) -> dict[str, Any]:
    """Simulate and write one shard; returns its record (also written as the sidecar ``.<name>.json``)."""
    from ev2hands.synth.dataset.pipeline import hand_models_from_config, iter_sequence
    from ev2hands.synth.dataset.writer import ShardWriter
    from ev2hands.synth.render.scene import SceneConfig

    camera = build_camera(cfg)
    hm = cfg["hand_model"]
    models = hand_models_from_config(hm)
    scene_cfg = SceneConfig.from_dict(cfg.get("scene"))
    started = time.perf_counter()
    stats_all: list[dict[str, Any]] = []
    writer = ShardWriter(
        out / shard.name,
        split=shard.split,
        seed=int(cfg["seed"]),
        config_yaml=_config_yaml(cfg),
        K=camera.K,
        width=camera.width,
        height=camera.height,
        num_pca_comps=int(hm["num_pca_comps"]),
        compression=str(cfg.get("compression", "gzip")),
        gap_us=int(cfg.get("sequence_gap_us", 100_000)),
    )
    with writer:
        for seq in shard.sequences:
            motion = build_motion(cfg, seq, models)
            motion_ss, sim_ss = seq.seed_sequences()
            subject = _subject_for(cfg, seq, motion_ss)
            esim_params = sequence_sensor_params(cfg, seq)
            writer.begin_sequence(
                action=seq.action_index,
                subject=seq.subject_id,
                duration_us=int(motion.duration_us),
                seed=seq.motion_seed,
                sensor=esim_params,
            )
            stats: dict[str, Any] = {}
            for chunk in iter_sequence(
                motion,
                subject,
                scene_cfg,
                camera,
                esim_params,
                sim_ss,
                sampling_cfg=cfg.get("sampling"),
                models=models,
                gt_rate_hz=float(cfg.get("gt_rate_hz", 1000)),
                stats=stats,
                progress=progress,
                gt_at_once=bool(seq.min_events),
                stop_after_events=seq.min_events,
            ):
                writer.add_events(chunk.events)
                if chunk.gt_t.size:
                    writer.add_gt(chunk.gt_t, chunk.gt)
            end_us = int(stats.get("end_us", motion.duration_us))
            writer.end_sequence(duration_us=end_us)
            stats_all.append(stats)
            shortfall = round(seq.duration_s * 1e6) - end_us
            if progress is not None and shortfall > 0:
                progress(shortfall)  # a capture shorter than planned: keep the bar's total honest
        record = writer.finish(
            {
                "config_sha256": config_fingerprint(cfg),
                "shard_index": shard.index,
                "actions": [s.action for s in shard.sequences],
                "subjects": [s.subject_id for s in shard.sequences],
                "wall_s": round(time.perf_counter() - started, 3),
                "num_subframes": int(sum(s["num_subframes"] for s in stats_all)),
                "num_unresolved_intervals": int(sum(s["num_unresolved"] for s in stats_all)),
            }
        )
    return record


def write_dataset_manifest(
    cfg: dict[str, Any], out: Path, plan: list[ShardSpec] | None = None
) -> dict[str, Any]:
    """Verify every planned shard (file + record + sha256) and write ``manifest.json``."""
    plan = plan if plan is not None else plan_dataset(cfg)
    fingerprint = config_fingerprint(cfg)
    records, missing = [], []
    for shard in plan:
        final = out / shard.name
        record = read_shard_record(final) if final.exists() else None
        if record is None:
            missing.append(shard.name)
            continue
        if record.get("config_sha256") != fingerprint:
            raise DatasetStateError(f"{final} was generated with a different config/seed")
        if file_sha256(final) != record["sha256"]:
            raise DatasetStateError(f"{final} fails its sha256 checksum; delete it and regenerate")
        records.append(record)
    if missing:
        raise DatasetStateError(
            f"cannot write the manifest: {len(missing)} shard(s) not finished yet: {missing[:8]} "
            f"(run them with shard=<index>, indices 0..{len(plan) - 1})"
        )
    camera = build_camera(cfg)
    hm = cfg["hand_model"]
    from ev2hands.synth.dataset.pipeline import hand_models_from_config

    model = hand_models_from_config(hm)[1]
    return write_manifest(
        out,
        records,
        seed=int(cfg["seed"]),
        size=str(cfg["size"]["name"]),
        actions=_actions(cfg),
        camera={"width": camera.width, "height": camera.height, "K": camera.K.tolist()},
        hand_model={
            "name": str(getattr(model, "name", "standin-v1")),
            "num_pca_comps": int(hm["num_pca_comps"]),
            "flat_hand_mean": bool(hm.get("flat_hand_mean", False)),
        },
        config=dataset_config(cfg),
        extra={"config_sha256": fingerprint, "gt_rate_hz": float(cfg.get("gt_rate_hz", 1000))},
    )


def generate_dataset(cfg: dict[str, Any]) -> dict[str, Any]:
    """Run the configured stage (all | shards | manifest | plan); returns a summary dict.

    The run holds the output directory's locks (``synth.dataset.manifest``): a full run (``shard=None``)
    or a manifest stage locks ``DIR/.generate.lock`` exclusively, a ``shard=<i>`` job shares it and locks
    ``.<shard>.lock``; a second run on the same directory fails at once with a ``DatasetStateError`` naming
    the lock instead of deleting or renaming the first run's files. Stale temporary files of a killed run
    are removed under the lock.
    """
    stage = str(cfg.get("stage", "all"))
    out = Path(str(cfg["output_dir"])).expanduser()
    if stage not in ("all", "shards", "manifest") or (stage == "manifest" and not out.is_dir()):
        return _generate_dataset(cfg)
    shard_sel = cfg.get("shard") if stage != "manifest" else None
    names = [s.name for s in plan_dataset(cfg)]  # a bad config fails before anything is created
    if shard_sel is not None and 0 <= int(shard_sel) < len(names):
        names = [names[int(shard_sel)]]
    out.mkdir(parents=True, exist_ok=True)
    with contextlib.ExitStack() as locks:
        locks.enter_context(file_lock(out / DIR_LOCK_NAME, shared=shard_sel is not None))
        if shard_sel is None:
            for stale in out.glob(f".{MANIFEST_NAME}.*.part"):
                stale.unlink(missing_ok=True)
        if stage != "manifest":
            for name in names:
                locks.enter_context(file_lock(shard_lock_path(out / name), what=f"shard {name}"))
        return _generate_dataset(cfg)


def _generate_dataset(cfg: dict[str, Any]) -> dict[str, Any]:
    stage = str(cfg.get("stage", "all"))
    if stage not in ("all", "shards", "manifest", "plan"):
        raise ValueError(f"stage must be all, shards, manifest or plan, got {stage!r}")
    out = Path(str(cfg["output_dir"])).expanduser()
    plan = plan_dataset(cfg)
    summary: dict[str, Any] = {"output_dir": str(out), "num_shards": len(plan), "stage": stage}
    if stage == "plan":
        summary["shards"] = [
            {"index": s.index, "file": s.name, "split": s.split, "actions": [q.action for q in s.sequences]}
            for s in plan
        ]
        return summary
    if stage in ("all", "shards"):
        shard_sel = cfg.get("shard")
        if shard_sel is None:
            todo = plan
        else:
            index = int(shard_sel)
            if not 0 <= index < len(plan):
                raise ValueError(f"shard must be in 0..{len(plan) - 1} for this size, got {index}")
            todo = [plan[index]]
        pending = prepare_output_dir(out, plan, todo, cfg)
        summary["skipped"] = [s.name for s in todo if s not in pending]
        total_us = sum(s.duration_us for s in pending)
        t0 = time.perf_counter()
        bar = None
        if cfg.get("progress", True) and pending:
            from tqdm.auto import tqdm

            bar = tqdm(total=round(total_us * 1e-3), unit="ms", desc=f"simulating {len(pending)} shard(s)")
        records = []
        try:
            for shard in pending:
                records.append(
                    generate_shard(cfg, shard, out, None if bar is None else lambda us: bar.update(us / 1e3))
                )
        finally:
            if bar is not None:
                bar.close()
        wall = time.perf_counter() - t0
        events = sum(r["num_events"] for r in records)
        seconds = sum(r["duration_us"] for r in records) * 1e-6
        summary.update(
            generated=[r["file"] for r in records],
            num_events=events,
            simulated_s=seconds,
            wall_s=wall,
            events_per_s=events / wall if wall > 0 else 0.0,
            simulated_s_per_wall_s=seconds / wall if wall > 0 else 0.0,
        )
    if stage == "manifest" or (stage == "all" and cfg.get("shard") is None):
        manifest = write_dataset_manifest(cfg, out, plan)
        summary["manifest"] = str(out / "manifest.json")
        summary["dataset_events"] = manifest["totals"]["num_events"]
        summary["dataset_duration_s"] = manifest["totals"]["duration_s"]
    return summary
