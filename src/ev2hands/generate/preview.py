"""Preview a generated shard: ``python -m ev2hands.generate.preview SHARD.h5 [--out P.png|P.gif] [--time T]``.

Each image shows, side by side: the RGB render (re-rendered from the shard's stored config, plan and seeds,
so it is exactly the frame the simulator saw, displayed with gamma 1/2.2) | the event frame of the last
``--window-ms`` (ON red, OFF blue) | the same events coloured by their label (left green, right blue,
background grey) | the rendered label map. With a ``.gif`` output, ``--frames`` images spread over the
sequence are written as an animation.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["main", "preview_frame", "render_at"]

LABEL_COLOURS = np.array([[90, 90, 90], [40, 200, 60], [40, 110, 255]], dtype=np.uint8)


def _load_shard(path: Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    import h5py
    from omegaconf import OmegaConf

    if not path.is_file():
        raise ValueError(f"shard {path} does not exist")
    with h5py.File(path, "r") as f:
        cfg = OmegaConf.to_container(OmegaConf.create(str(f.attrs["config"])), resolve=True)
        seqs = {k: f[f"sequences/{k}"][:] for k in f["sequences"]}
    assert isinstance(cfg, dict)
    return cfg, seqs  # type: ignore[return-value]


def render_at(shard: str | Path, sequence: int, t_local_us: int) -> tuple[Any, Any]:
    """Re-render sequence ``sequence`` of ``shard`` at local time ``t_local_us``: ``(Render, camera)``."""
    from ev2hands.generate.dataset import _subject_for, build_camera, build_motion, plan_dataset
    from ev2hands.synth.pipeline import build_scene, load_hand_models

    path = Path(shard)
    cfg, _ = _load_shard(path)
    plan = {s.name: s for s in plan_dataset(cfg)}
    if path.name not in plan:
        raise ValueError(f"{path.name} is not a shard of the dataset described by its own config")
    spec = plan[path.name].sequences[sequence]
    hm = cfg["hand_model"]
    models = load_hand_models(int(hm["num_pca_comps"]), bool(hm.get("flat_hand_mean", False)))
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

    path = Path(shard)
    _, seqs = _load_shard(path)
    num = len(seqs["action"])
    if not 0 <= sequence < num:
        raise ValueError(f"--sequence must be in 0..{num - 1}, got {sequence}")
    duration = int(seqs["duration_us"][sequence])
    t_local = duration // 2 if t_s is None else round(t_s * 1e6)
    render, camera = render_at(path, sequence, t_local)
    t_abs = int(seqs["t_start_us"][sequence]) + t_local
    with h5py.File(path, "r") as f:
        lo, hi = int(seqs["event_offset"][sequence]), int(seqs["event_offset"][sequence + 1])
        t = f["events/t"][lo:hi]
        a, b = np.searchsorted(t, [t_abs - round(window_ms * 1e3), t_abs], side="right")
        x = f["events/x"][lo + a : lo + b].astype(np.int64)
        y = f["events/y"][lo + a : lo + b].astype(np.int64)
        p = f["events/p"][lo + a : lo + b]
        lab = f["events/label"][lo + a : lo + b]
    h, w = camera.height, camera.width
    rgb = (np.clip(render.rgb, 0, 1) ** (1 / 2.2) * 255).astype(np.uint8)
    polarity = np.full((h, w, 3), 255, np.uint8)
    polarity[y[p > 0], x[p > 0]] = [220, 30, 30]
    polarity[y[p < 0], x[p < 0]] = [30, 60, 220]
    by_label = np.zeros((h, w, 3), np.uint8)
    by_label[y, x] = LABEL_COLOURS[np.minimum(lab, 2)]
    label_map = LABEL_COLOURS[np.minimum(render.label, 2)].copy()
    label_map[render.label == 0] = 0
    return np.concatenate([rgb, polarity, by_label, label_map], axis=1)


def main(argv: list[str] | None = None) -> Path:
    """CLI entry; returns the written path."""
    from PIL import Image

    parser = argparse.ArgumentParser(
        prog="python -m ev2hands.generate.preview", description=__doc__.split("\n")[0]
    )
    parser.add_argument("shard", type=Path)
    parser.add_argument(
        "--out", type=Path, default=None, help="PNG or GIF path (default: <shard>.preview.png)"
    )
    parser.add_argument("--sequence", type=int, default=0, help="sequence index within the shard")
    parser.add_argument(
        "--time", type=float, default=None, help="seconds from the sequence start (default: middle)"
    )
    parser.add_argument("--window-ms", type=float, default=5.0, help="event window ending at --time")
    parser.add_argument("--frames", type=int, default=12, help="number of GIF frames")
    args = parser.parse_args(argv)
    out = args.out or args.shard.with_suffix(".preview.png")
    if out.suffix.lower() == ".gif":
        _, seqs = _load_shard(args.shard)
        duration = int(seqs["duration_us"][args.sequence]) * 1e-6
        times = np.linspace(args.window_ms * 1e-3, duration, max(args.frames, 2))
        frames = [
            Image.fromarray(preview_frame(args.shard, args.sequence, float(t), args.window_ms)) for t in times
        ]
        tmp = out.with_name(f".{out.name}.tmp.gif")
        frames[0].save(tmp, save_all=True, append_images=frames[1:], duration=120, loop=0)
    else:
        tmp = out.with_name(f".{out.name}.tmp.png")
        Image.fromarray(preview_frame(args.shard, args.sequence, args.time, args.window_ms)).save(tmp)
    tmp.replace(out)
    print(f"wrote {out}")
    return out


if __name__ == "__main__":
    main()
