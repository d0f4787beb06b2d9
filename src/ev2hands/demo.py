"""``python -m ev2hands.demo`` (``make demo``): the main job on a fresh CPU machine.

1. Draws the embedded stand-in hands (not MANO) in a few poses, exports their meshes, and simulates a short
   two-hand clip (RGB | events | labels).
2. Generates the ``demo`` synthetic dataset (``size=demo``) if it is missing (two shard processes at once).
3. Trains ``+experiment=quickstart`` (the full model at CPU size), tests it on the best validation
   checkpoint and writes ``<out>/quickstart/`` with ``model.ckpt``, ``metrics.json``,
   ``test_predictions.npz`` and ``pck_curves.png``.
4. Prints the test R-AUC / RR-AUC / MPJPE beside the mean-pose baseline's (the training split's mean
   root-relative pose at its mean position), so you can see that it learned.
5. Tracks one synthetic test sequence with the trained model at 1 kHz (the streaming tracker, as on a
   recording) into ``<out>/tracking/``: ``predictions.npz`` and a video with the ground truth beside the
   prediction.
6. Tracks the shared real one-hand recording (EDAT24 ``place``, DAVIS240C, read with ``flip_y=True``) with
   the shipped pretrained model (``ev2hands.pretrained_checkpoint()``) into ``<out>/tracking_real/``:
   ``predictions.npz``, ``video.gif`` (projected skeletons over the events) and ``summary.json`` (presence
   rates, label-free agreement). The recording is looked for in ``$EV2HANDS_REAL_EVENTS_DIR``, else
   ``../shared/real_events`` beside the repository; without it the step is skipped with one message.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "DEMO_POSES",
    "ensure_dataset",
    "main",
    "render_hand_poses",
    "run_demo",
    "simulate_clip",
    "track_real_recording",
    "train_quickstart",
]

#: The shared real recording of step 6, relative to the real-recordings folder (a jAER ``.npy``, y up).
REAL_RECORDING = Path("edat24_place_davis240c") / "place_example_events.npy"

#: Named finger poses as PCA coefficients of the stand-in model (component 0 curls all fingers, 1 spreads
#: them, 2 opposes the thumb, 3-6 curl index/middle/ring/pinky; see docs/hand_model.md).
DEMO_POSES: dict[str, list[float]] = {
    "flat": [0.0] * 7,
    "relaxed": [1.5, 0.3, 0.5, 0.0, 0.0, 0.0, 0.0],
    "fist": [5.5, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0],
    "spread": [-0.5, 1.6, 0.0, 0.0, 0.0, 0.0, 0.0],
    "point": [2.5, 0.0, 1.5, -2.5, 0.0, 0.0, 0.0],
}

SKIN_RGB = np.array([0.80, 0.55, 0.45])
BACKGROUND_RGB = np.array([0.12, 0.12, 0.14])


@dataclass(frozen=True)
class DemoOutputs:
    """Paths written by :func:`run_demo`."""

    poses_png: Path
    meshes: list[Path]
    clip_png: Path
    num_events: int
    num_left: int
    num_right: int


def _shade_mesh(vertices: np.ndarray, faces: np.ndarray, camera: object) -> tuple[np.ndarray, np.ndarray]:
    """Headlight Lambert render of one mesh: ``(H,W,3)`` float RGB in [0,1] and its ``(H,W)`` mask."""
    from ev2hands.synth.render.raster import interpolate, rasterize
    from ev2hands.synth.render.shading import vertex_normals

    fragments = rasterize(vertices, faces, camera)  # type: ignore[arg-type]
    normals = interpolate(fragments, faces, vertex_normals(vertices, faces))
    points = interpolate(fragments, faces, vertices)
    normals /= np.linalg.norm(normals, axis=-1, keepdims=True) + 1e-12
    view = -points / (np.linalg.norm(points, axis=-1, keepdims=True) + 1e-12)
    lambert = np.abs(np.sum(normals * view, axis=-1))
    mask = fragments.face_id >= 0
    shade = 0.25 + 0.75 * lambert
    image = np.where(mask[..., None], shade[..., None] * SKIN_RGB, BACKGROUND_RGB)
    return np.clip(image, 0.0, 1.0), mask


def render_hand_poses(
    out_dir: Path, poses: dict[str, Sequence[float]] | None = None, tile: tuple[int, int] = (240, 200)
) -> tuple[Path, list[Path]]:
    """Render left and right stand-in hands in each pose (palm towards the camera) into one PNG grid.

    Also exports every posed mesh as ``.ply``. Returns the PNG path and the mesh paths.
    """
    import torch
    import trimesh
    from PIL import Image, ImageDraw

    from ev2hands.hands.layer import load_hand_model
    from ev2hands.synth.render.camera import PinholeCamera

    poses = poses or DEMO_POSES
    width, height = tile
    camera = PinholeCamera.from_vfov(width, height, 40.0)
    mesh_dir = out_dir / "meshes"
    mesh_dir.mkdir(parents=True, exist_ok=True)
    rows, mesh_paths = [], []
    for side in ("left", "right"):
        num_comps = max(len(c) for c in poses.values())
        model = load_hand_model(side, num_pca_comps=num_comps)
        faces = model.faces.numpy()
        coeffs = torch.tensor([list(c) + [0.0] * (num_comps - len(c)) for c in poses.values()])
        # Rotate the palm (−y in the rest pose) towards the camera (−z), fingers up the image.
        flip = 1.0 if side == "right" else -1.0
        orient = torch.tensor([[np.pi / 2, 0.0, 0.0]]).expand(len(poses), 3)
        out = model(global_orient=orient, hand_pose=coeffs)
        tiles = []
        for name, verts in zip(poses, out.vertices.detach().double().numpy()):
            centred = verts - verts.mean(axis=0)
            rot_z = np.array([[0.0, flip, 0.0], [-flip, 0.0, 0.0], [0.0, 0.0, 1.0]])
            placed = centred @ rot_z.T + np.array([0.0, 0.0, 0.42])
            image, _ = _shade_mesh(placed, faces, camera)
            tiles.append((image * 255).astype(np.uint8))
            path = mesh_dir / f"{side}_{name}.ply"
            trimesh.Trimesh(verts, faces, process=False).export(path)
            mesh_paths.append(path)
        rows.append(np.concatenate(tiles, axis=1))
    grid = Image.fromarray(np.concatenate(rows, axis=0))
    draw = ImageDraw.Draw(grid)
    for r, side in enumerate(("left", "right")):
        for c, name in enumerate(poses):
            draw.text((c * width + 6, r * height + 4), f"{side} {name}", fill=(230, 230, 230))
    png = out_dir / "hands_poses.png"
    grid.save(png)
    return png, mesh_paths


def simulate_clip(
    out_dir: Path, action: str = "clap", duration_s: float = 0.6, seed: int = 0, window_us: int = 10_000
) -> tuple[Path, np.ndarray]:
    """Simulate a short clip of ``action`` and save RGB | events | per-event labels at three instants."""
    from PIL import Image

    from ev2hands.synth.dataset.pipeline import build_scene, load_hand_models, simulate_sequence
    from ev2hands.synth.dataset.preview import label_image, polarity_image
    from ev2hands.synth.motion.actions import make_action
    from ev2hands.synth.motion.subjects import make_subjects
    from ev2hands.synth.render.camera import PinholeCamera

    camera = PinholeCamera.davis346()
    subject = make_subjects("test", 1, seed=seed)[0]
    models = load_hand_models(6)
    motion = make_action(action, duration_s, subject, seed=seed, models=models)
    result = simulate_sequence(motion, subject, None, camera, None, seed)
    events = result.events
    scene, _ = build_scene(motion, subject, None, camera, seed, models=models)
    rows = []
    for frac in (0.25, 0.5, 0.75):
        t_end = int(frac * motion.duration_us)
        sel = (events["t"] >= t_end - window_us) & (events["t"] < t_end)
        chunk = events[sel]
        render = scene.render(scene.geometry(np.array([t_end], dtype=np.int64)))
        rgb = (np.clip(render.rgb, 0.0, 1.0) ** (1 / 2.2) * 255).astype(np.uint8)
        frame = polarity_image(chunk["x"], chunk["y"], chunk["p"], camera.height, camera.width)
        labels = label_image(chunk["x"], chunk["y"], chunk["label"], camera.height, camera.width)
        rows.append(np.concatenate([rgb, frame, labels], axis=1))
    png = out_dir / f"events_{action}.png"
    Image.fromarray(np.concatenate(rows, axis=0)).save(png)
    return png, events


def run_demo(out_dir: Path, action: str = "clap", duration_s: float = 0.6, seed: int = 0) -> DemoOutputs:
    """Step 1: the hand-pose grid, meshes and the simulated clip into ``out_dir``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    poses_png, meshes = render_hand_poses(out_dir)
    clip_png, events = simulate_clip(out_dir, action=action, duration_s=duration_s, seed=seed)
    labels = events["label"]
    return DemoOutputs(
        poses_png=poses_png,
        meshes=meshes,
        clip_png=clip_png,
        num_events=len(events),
        num_left=int(np.count_nonzero(labels == 1)),
        num_right=int(np.count_nonzero(labels == 2)),
    )


def _run(command: list[str], what: str) -> None:
    print(f"\n$ {' '.join(command)}", flush=True)
    result = subprocess.run(command, check=False)
    if result.returncode != 0:
        raise SystemExit(f"demo: {what} failed (exit {result.returncode}); the command is printed above")


def ensure_dataset(root: Path, size: str = "demo", jobs: int = 2) -> Path:
    """Generate the ``size`` synthetic dataset into ``root`` unless its manifest exists."""
    if (root / "manifest.json").is_file():
        print(f"dataset: {root} (already generated)")
        return root
    generate = [sys.executable, "-m", "ev2hands.generate", f"size={size}", f"output_dir={root}"]
    if jobs > 1 and size in ("demo", "quick"):  # 6 shards each: run them in parallel, then merge
        shards = ["-m", *generate[3:], "shard=range(0,6)", "hydra/launcher=joblib",
                  f"hydra.launcher.n_jobs={jobs}", f"hydra.sweep.dir={root}/.generate_multirun"]  # fmt: skip
        _run([*generate[:3], *shards], "generating the dataset shards")
    _run([*generate, "stage=all"], "generating the dataset")
    return root


def train_quickstart(run_dir: Path, data_root: Path, overrides: Sequence[str] = ()) -> dict[str, float]:
    """Train, validate and test ``+experiment=quickstart`` into ``run_dir``; returns its ``metrics.json``."""
    command = [sys.executable, "-m", "ev2hands", "+experiment=quickstart", f"hydra.run.dir={run_dir}",
               f"data.root={data_root}", *overrides]  # fmt: skip
    _run(command, "training")
    metrics = json.loads((run_dir / "metrics.json").read_text())
    checkpoints = run_dir / "checkpoints"
    best = checkpoints / "best.ckpt"
    shutil.copyfile(best if best.is_file() else checkpoints / "last.ckpt", run_dir / "model.ckpt")
    return metrics


def track_test_sequence(out_dir: Path, data_root: Path, ckpt_path: Path, sequence: int = 0) -> Any:
    """Step 5: cut one test sequence out of the dataset and track it (video with the ground truth)."""
    from ev2hands.predict import synthetic_test_recording, track_recording

    recording = synthetic_test_recording(data_root, out_dir, split="test", sequence=sequence)
    print(
        f"\ntracking test sequence {recording.sequence} ('{recording.action}') with {ckpt_path}", flush=True
    )
    return track_recording(recording.events_path, ckpt_path, out_dir, gt=recording.gt, video="video.gif")


def real_events_dir() -> Path:
    """``$EV2HANDS_REAL_EVENTS_DIR``, else ``../shared/real_events`` beside the repository checkout (or, for
    a non-editable install, beside the working directory, where ``make demo`` runs)."""
    env = os.environ.get("EV2HANDS_REAL_EVENTS_DIR")
    if env:
        return Path(env)
    beside_repo = Path(__file__).resolve().parents[2].parent / "shared" / "real_events"
    beside_cwd = Path.cwd().resolve().parent / "shared" / "real_events"
    return beside_repo if beside_repo.is_dir() or not beside_cwd.is_dir() else beside_cwd


def track_real_recording(out_dir: Path, real_dir: Path | None = None, ckpt_path: Path | None = None) -> Any:
    """Step 6: track the shared one-hand DAVIS240C recording (``flip_y=True``) with the shipped model into
    ``out_dir`` (``predictions.npz``, ``video.gif``, ``summary.json``). Returns the tracker's outputs, or
    None (after printing one line saying where it looked) when the recording is not there."""
    from ev2hands.predict import track_recording
    from ev2hands.pretrained import checkpoint_label, pretrained_checkpoint

    path = (real_events_dir() if real_dir is None else Path(real_dir)) / REAL_RECORDING
    if not path.is_file():
        print(
            f"\nreal recording: skipped, {path} not found "
            f"(set EV2HANDS_REAL_EVENTS_DIR to the folder holding "
            f"{REAL_RECORDING.parent}/)",
            flush=True,
        )
        return None
    ckpt = pretrained_checkpoint() if ckpt_path is None else Path(ckpt_path)
    print(f"\ntracking the real recording {path} (flip_y=true) with {checkpoint_label(ckpt)}", flush=True)
    return track_recording(
        path, ckpt, out_dir, video="video.gif", read_options={"flip_y": True}, progress=False
    )


def format_comparison(metrics: dict[str, float]) -> str:
    """Model vs mean-pose baseline, one metric a line."""
    rows = [("R-AUC (0-100 mm)", "r_auc", True), ("RR-AUC (0-100 mm)", "rr_auc", True),
            ("R-AUC (0-50 mm)", "r_auc_50", True), ("MPJPE (mm)", "mpjpe_mm", False),
            ("MRRPE (mm)", "mrrpe_mm", False)]  # fmt: skip
    lines = [f"  {'test metric':<20} {'model':>10} {'mean-pose baseline':>20}"]
    for label, key, _ in rows:
        model, base = metrics.get(f"test/{key}"), metrics.get(f"baseline/{key}")
        fmt = (lambda v: "n/a" if v is None else f"{v:.3f}") if "auc" in key else (
            lambda v: "n/a" if v is None else f"{v:.1f}")  # fmt: skip
        lines.append(f"  {label:<20} {fmt(model):>10} {fmt(base):>20}")
    for extra, label in (("coll_pct", "Coll% (pred)"), ("seg_miou", "seg mIoU")):
        if f"test/{extra}" in metrics and metrics[f"test/{extra}"] is not None:
            lines.append(f"  {label:<20} {metrics[f'test/{extra}']:>10.3f}")
    return "\n".join(lines)


def learned(metrics: dict[str, float], margin: float = 0.02) -> bool:
    """Whether the model beats the mean-pose baseline on both R-AUC and RR-AUC by ``margin``."""
    return all(
        (metrics.get(f"test/{k}") or 0.0) > (metrics.get(f"baseline/{k}") or 0.0) + margin
        for k in ("r_auc", "rr_auc")
    )


def main(argv: Sequence[str] | None = None) -> None:
    """Command-line entry of the demo."""
    from ev2hands.synth.motion.actions import ACTIONS

    parser = argparse.ArgumentParser(prog="python -m ev2hands.demo", description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("demo_output"), help="output folder")
    parser.add_argument(
        "--data", type=Path, default=Path("data/synthetic/demo"), help="demo dataset folder (size=demo)"
    )
    parser.add_argument(
        "--action", default="clap", help=f"action of the simulated clip: {', '.join(ACTIONS)}"
    )
    parser.add_argument("--duration", type=float, default=0.6, help="clip length in seconds (> 0)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--jobs", type=int, default=2, help="parallel shard processes for the dataset")
    parser.add_argument("--skip-train", action="store_true", help="only step 1 (pictures and clip)")
    parser.add_argument(
        "--skip-track", action="store_true", help="do not track a test sequence after training"
    )
    parser.add_argument(
        "--skip-real", action="store_true", help="do not track the shared real recording at the end"
    )
    parser.add_argument("overrides", nargs="*", help="extra training overrides, e.g. trainer.max_steps=300")
    args = parser.parse_args(argv)
    if args.action not in ACTIONS:
        parser.error(f"--action {args.action!r}: unknown action; choose one of {', '.join(ACTIONS)}")
    if not args.duration > 0:
        parser.error(f"--duration {args.duration}: must be a positive number of seconds")
    if args.jobs < 1:
        parser.error(f"--jobs {args.jobs}: must be at least 1")
    start = time.perf_counter()
    outputs = run_demo(args.out, action=args.action, duration_s=args.duration, seed=args.seed)
    print("ev2hands demo (embedded stand-in hand model — not MANO)")
    print(f"  hand poses      : {outputs.poses_png.resolve()}")
    print(f"  posed meshes    : {len(outputs.meshes)} .ply files in {outputs.meshes[0].parent.resolve()}")
    print(
        f"  event clip      : {outputs.clip_png.resolve()}  (RGB | events ON red / OFF blue | labels: "
        f"left green, right blue)"
    )
    print(
        f"  simulated       : {outputs.num_events:,} events in {args.duration:.2f} s of '{args.action}' "
        f"({outputs.num_left:,} left-hand, {outputs.num_right:,} right-hand)"
    )
    if args.skip_train:
        print(f"  done in {time.perf_counter() - start:.1f} s")
        return
    os.environ.setdefault("WANDB_MODE", "offline")
    data_root = ensure_dataset(args.data, jobs=args.jobs)
    run_dir = args.out / "quickstart"
    metrics = train_quickstart(run_dir, data_root, args.overrides)
    print("\nquickstart (small Ev2Hands net, EC + attention + L_seg, no IAL) on the size=demo test split:")
    print(format_comparison(metrics))
    verdict = (
        "learned: beats the mean-pose baseline" if learned(metrics) else "did NOT beat the mean-pose baseline"
    )
    print(f"  -> {verdict}")
    print(f"  model           : {(run_dir / 'model.ckpt').resolve()}")
    print(f"  metrics         : {(run_dir / 'metrics.json').resolve()}")
    print(f"  predictions     : {(run_dir / 'test_predictions.npz').resolve()}")
    print(f"  PCK curves      : {(run_dir / 'pck_curves.png').resolve()}")
    if not args.skip_track:
        tracked = track_test_sequence(args.out / "tracking", data_root, run_dir / "model.ckpt")
        print(tracked.summary())
    if not args.skip_real:
        real = track_real_recording(args.out / "tracking_real")
        if real is not None:
            print(real.summary())
    print(f"  done in {time.perf_counter() - start:.1f} s")


if __name__ == "__main__":
    main()
