"""Pictures of generated data: re-rendered frames, event frames by polarity and by label.

Used by ``python -m ev2hands.generate.preview`` and the demo. A shard preview shows, side by side: the RGB
render (re-rendered from the shard's stored config, plan and seeds, so it is exactly the frame the simulator
saw, displayed with gamma 1/2.2) | the event frame of the last ``window_ms`` (ON red, OFF blue) | the same
events coloured by their label (left green, right blue, background grey) | the rendered label map.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["LABEL_COLOURS", "label_image", "polarity_image", "preview_frame", "render_at", "shard_timeline"]

#: RGB per class: 0 background/forearm grey, 1 left green, 2 right blue, 3 noise/no class white.
LABEL_COLOURS = np.array([[90, 90, 90], [40, 200, 60], [40, 110, 255], [255, 255, 255]], dtype=np.uint8)


def polarity_image(x: np.ndarray, y: np.ndarray, p: np.ndarray, height: int, width: int) -> np.ndarray:
    """``(H,W,3)`` uint8 event frame: white background, ON events red, OFF events blue (latest wins)."""
    image = np.full((height, width, 3), 255, np.uint8)
    x, y = np.asarray(x, np.int64), np.asarray(y, np.int64)
    image[y[p > 0], x[p > 0]] = [220, 30, 30]
    image[y[p < 0], x[p < 0]] = [30, 60, 220]
    return image


def label_image(
    x: np.ndarray, y: np.ndarray, label: np.ndarray, height: int, width: int, background: int = 0
) -> np.ndarray:
    """``(H,W,3)`` uint8 picture of events coloured by label (:data:`LABEL_COLOURS`) on a dark background."""
    image = np.full((height, width, 3), background, np.uint8)
    image[np.asarray(y, np.int64), np.asarray(x, np.int64)] = LABEL_COLOURS[np.minimum(label, 3)]
    return image


def shard_timeline(shard: str | Path, sequence: int) -> float:
    """Duration in seconds of sequence ``sequence`` of ``shard``."""
    _, seqs = _load_shard(Path(shard))
    return float(seqs["duration_us"][sequence]) * 1e-6


def _load_shard(path: Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    import h5py
    from omegaconf import OmegaConf

    from ev2hands._hdf5 import check_hdf5_self_contained

    if not path.is_file():
        raise ValueError(f"shard {path} does not exist")
    with h5py.File(path, "r") as f:
        check_hdf5_self_contained(f, path)
        cfg = OmegaConf.to_container(OmegaConf.create(str(f.attrs["config"])), resolve=True)
        seqs = {k: v[:] for k, v in f["sequences"].items() if isinstance(v, h5py.Dataset)}
    assert isinstance(cfg, dict)
    return cfg, seqs  # type: ignore[return-value]


def render_at(shard: str | Path, sequence: int, t_local_us: int) -> tuple[Any, Any]:
    """Re-render sequence ``sequence`` of ``shard`` at local time ``t_local_us``: ``(Render, camera)``."""
    from ev2hands.synth.dataset.dataset import _subject_for, build_camera, build_motion, plan_dataset
    from ev2hands.synth.dataset.pipeline import build_scene, hand_models_from_config

    path = Path(shard)
    cfg, _ = _load_shard(path)
    plan = {s.name: s for s in plan_dataset(cfg)}
    if path.name not in plan:
        raise ValueError(f"{path.name} is not a shard of the dataset described by its own config")
    spec = plan[path.name].sequences[sequence]
    hm = cfg["hand_model"]
    models = hand_models_from_config(hm)
    motion = build_motion(cfg, spec, models)
    motion_ss, sim_ss = spec.seed_sequences()
    camera = build_camera(cfg)
    scene, _ = build_scene(
        motion, _subject_for(cfg, spec, motion_ss), cfg.get("scene"), camera, sim_ss, models
    )
    t = int(np.clip(t_local_us, 0, motion.duration_us))
    geo = scene.geometry(np.array([t], dtype=np.int64))
    return scene.render(geo, 0), camera


def preview_frame(
    shard: str | Path, sequence: int = 0, t_s: float | None = None, window_ms: float = 5.0
) -> np.ndarray:
    """(H, 4W, 3) uint8 panel: RGB | events by polarity | events by label | label map."""
    import h5py

    from ev2hands._hdf5 import check_hdf5_self_contained

    path = Path(shard)
    _, seqs = _load_shard(path)
    num = len(seqs["action"])
    if not 0 <= sequence < num:
        raise ValueError(f"--sequence must be in 0..{num - 1}, got {sequence}")
    duration = int(seqs["duration_us"][sequence])
    if t_s is not None and not 0.0 <= t_s <= duration * 1e-6:
        raise ValueError(f"--time must lie in [0, {duration * 1e-6:g}] s for sequence {sequence}, got {t_s}")
    t_local = duration // 2 if t_s is None else round(t_s * 1e6)
    render, camera = render_at(path, sequence, t_local)
    t_abs = int(seqs["t_start_us"][sequence]) + t_local
    with h5py.File(path, "r") as f:
        check_hdf5_self_contained(f, path)
        lo, hi = int(seqs["event_offset"][sequence]), int(seqs["event_offset"][sequence + 1])
        t = f["events/t"][lo:hi]
        a, b = np.searchsorted(t, [t_abs - round(window_ms * 1e3), t_abs], side="right")
        x = f["events/x"][lo + a : lo + b].astype(np.int64)
        y = f["events/y"][lo + a : lo + b].astype(np.int64)
        p = f["events/p"][lo + a : lo + b]
        lab = f["events/label"][lo + a : lo + b]
    h, w = camera.height, camera.width
    rgb = (np.clip(render.rgb, 0, 1) ** (1 / 2.2) * 255).astype(np.uint8)
    polarity = polarity_image(x, y, p, h, w)
    by_label = label_image(x, y, lab, h, w)
    label_map = LABEL_COLOURS[np.minimum(render.label, 3)].copy()
    label_map[render.label == 0] = 0
    return np.concatenate([rgb, polarity, by_label, label_map], axis=1)
