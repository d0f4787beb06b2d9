"""One call from a recording to outputs: :func:`track_recording` (used by the CLI and ``make demo``), and
:func:`synthetic_test_recording` (a synthetic test sequence as a recording file + its ground truth)."""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ev2hands.pretrained import checkpoint_label

from .agreement import AgreementAccumulator
from .camera import CameraSpec, camera_from_config
from .outputs import (
    PredictionAccumulator,
    atomic_file,
    begin_output_set,
    expand_gaps,
    finish_output_set,
    hand_faces,
    parquet_available,
    write_meshes,
    write_predictions_npz,
    write_predictions_table,
)
from .tracker import STAGES, Tracker, training_camera_spec

__all__ = [
    "SyntheticRecording",
    "TrackOutputs",
    "agreement_line",
    "guessed_intrinsics_line",
    "recording_intrinsics",
    "synthetic_test_recording",
    "track_recording",
]


@dataclass
class TrackOutputs:
    """What :func:`track_recording` wrote and measured."""

    output_dir: Path
    predictions: Path
    table: Path | None = None
    meshes: Path | None = None
    video: Path | None = None
    completion: Path | None = None  # completion.json, written last (outputs.check_output_set)
    run_id: str = ""
    num_steps: int = 0  # window steps covered, rows and no-data spans
    num_gap_steps: int = 0  # steps of the no-data spans (no rows; predictions.npz gap_*)
    num_valid: int = 0
    present_rate: tuple[float, float] = (0.0, 0.0)  # share of valid steps with the hand present
    any_present_rate: float = 0.0  # share of valid steps with at least one hand present
    wall_s: float = 0.0
    windows_per_s: float = 0.0
    realtime_factor: float = 0.0  # recording seconds processed per wall second
    timings: dict[str, float] = field(default_factory=dict)
    num_dropped_events: int = 0
    model: str = ""  # the checkpoint used: path and short sha256
    intrinsics: str = ""  # where the recording's intrinsics came from: config | file | guessed
    tta: str = "none"  # test-time augmentation of the network: none | mirror
    recording_camera: dict[str, Any] = field(default_factory=dict)  # width, height, K of the recording
    agreement: dict[str, Any] = field(default_factory=dict)  # label-free agreement (predict.agreement)

    def summary(self) -> str:
        """A short human-readable summary (printed by the CLI)."""
        gaps = f", {self.num_gap_steps} in no-data spans" if self.num_gap_steps else ""
        lines = []
        if self.intrinsics == "guessed" and self.recording_camera:
            lines.append(guessed_intrinsics_line(self.recording_camera))
        lines += [
            f"tracked {self.num_steps} steps ({self.num_valid} with data{gaps}) in {self.wall_s:.1f} s: "
            f"{self.windows_per_s:,.0f} windows/s, real-time factor {self.realtime_factor:.2f}",
            f"hands present: left {self.present_rate[0]:.1%}, right {self.present_rate[1]:.1%} "
            "of steps with data",
        ]
        if self.agreement:
            lines.append(agreement_line(self.agreement))
        lines.append(f"predictions: {self.predictions}")
        for name in ("table", "meshes", "video"):
            if getattr(self, name) is not None:
                lines.append(f"{name}: {getattr(self, name)}")
        total = sum(self.timings.values()) or 1.0
        lines.append("stages: " + ", ".join(f"{k} {v / total:.0%}" for k, v in self.timings.items()))
        return "\n".join(lines)


def guessed_intrinsics_line(camera: dict[str, Any]) -> str:
    """The one line that says the intrinsics were guessed and how to give them."""
    K = np.asarray(camera["K"], np.float64)
    return (
        f"camera intrinsics GUESSED for this {camera['width']}x{camera['height']} recording (same vertical "
        f"field of view as the training camera: fx = fy = {K[0, 0]:.1f} px, cx = {K[0, 2]:.1f}, "
        f"cy = {K[1, 2]:.1f}); give the calibrated ones with +camera.fx=.. +camera.fy=.. +camera.cx=.. "
        "+camera.cy=.. or camera.K=[[fx,0,cx],[0,fy,cy],[0,0,1]] (docs/tracking.md)"
    )


def agreement_line(agreement: dict[str, Any]) -> str:
    """One summary line of the label-free agreement (``ev2hands.predict.agreement``)."""
    a = agreement
    if not a.get("present_steps"):
        return "agreement (label-free): no valid step with a present hand"

    def num(key: str, suffix: str = "") -> str:
        return "n/a" if a.get(key) is None else f"{a[key]:.2f}{suffix}"

    wild = "n/a" if a.get("wild_pct") is None else f"{a['wild_pct']:.1f}%"
    return (
        f"agreement (label-free): density lift {num('lift_mean')} (median {num('lift_median')}) vs "
        f"constant {num('constant_lift_mean')} (median {num('constant_lift_median')}) = "
        f"{num('lift_vs_constant', 'x')} over {a['measured_steps']} steps; wild {wild} of "
        f"{a['present_steps']} steps with a hand"
    )


def _intrinsics_source(camera: dict[str, Any] | CameraSpec | None, file_K: np.ndarray | None) -> str:
    """``config`` (camera K or fx/fy/cx/cy given), ``file`` (stored in the recording) or ``guessed``
    (the same-vertical-FoV rule, or the training camera's for a recording of its size)."""
    if isinstance(camera, CameraSpec):
        return "config"
    cfg = dict(camera or {})
    if cfg.get("K") is not None or all(cfg.get(k) is not None for k in ("fx", "fy", "cx", "cy")):
        return "config"
    return "file" if file_K is not None else "guessed"


def recording_intrinsics(path: str | os.PathLike[str]) -> np.ndarray | None:
    """Intrinsics ``K (3,3)`` stored in a recording, if any: ev2hands shards (``camera/K``), ``.npz`` with a
    ``K`` array; None otherwise (Ev2Hands-R pickles are handled by :func:`track_recording`)."""
    from ev2hands._hdf5 import UnsafeHDF5Error, check_hdf5_self_contained

    path = Path(path)
    suffix = path.suffix.lower()
    try:
        if suffix in (".h5", ".hdf5"):
            import h5py

            with h5py.File(path, "r") as fh:
                check_hdf5_self_contained(fh, path)
                if "camera/K" in fh:
                    return np.asarray(fh["camera/K"][()], np.float64)
        elif suffix == ".npz":
            with np.load(path, allow_pickle=False) as z:
                if "K" in z.files:
                    return np.asarray(z["K"], np.float64)
    except UnsafeHDF5Error:
        raise
    except Exception:
        return None  # the reader reports unreadable files with a clear message
    return None


def _frames_for_video(
    tracker: Tracker,
    pred: dict[str, np.ndarray],
    points: dict[int, np.ndarray],
    vertices: dict[int, np.ndarray],
    gt: dict[str, np.ndarray] | None,
    row_index: np.ndarray,
) -> list[np.ndarray]:
    """Frames of the kept steps; ``row_index (T,)`` the window index of each row of ``pred``."""
    from .video import render_panels

    faces = hand_faces()
    frames = []
    t_all = pred["t_us"]
    for step in sorted(set(points) | set(vertices)):
        k = int(np.searchsorted(row_index, step))
        if k >= len(t_all) or row_index[k] != step:
            continue
        gt_j = gt_p = None
        if gt is not None and len(gt["t_us"]):
            g = int(np.searchsorted(gt["t_us"], t_all[k], side="right")) - 1
            g = min(max(g, 0), len(gt["t_us"]) - 1)
            gt_j, gt_p = gt["joints"][g], gt.get("present", np.ones((len(gt["t_us"]), 2), bool))[g]
        frames.append(
            render_panels(
                int(t_all[k]), points.get(step), vertices.get(step), pred["present"][k],
                tracker.training_camera, faces, joints=pred["joints"][k], gt_joints=gt_j, gt_present=gt_p,
                valid=bool(pred["valid"][k]), t_offset_us=int(t_all[0]) - tracker.window_us,
            )
        )  # fmt: skip
    return frames


def _check_output_options(table: str | None, meshes: str | None, video: str | None) -> None:
    """Refuse bad output options before tracking (so a bad option never leaves a folder half-replaced)."""
    if table is not None and table not in ("csv", "parquet"):
        raise ValueError(f"table format must be 'csv' or 'parquet', got {table!r}")
    if table == "parquet" and not parquet_available():
        raise ValueError(
            "table format 'parquet' needs pyarrow, which is not installed; use csv or pip install pyarrow"
        )
    if meshes is not None and meshes not in ("ply", "obj", "glb"):
        raise ValueError(f"mesh format must be ply, obj or glb, got {meshes!r}")
    if video and Path(video).suffix.lower() not in (".gif", ".mp4"):
        raise ValueError(f"{video}: video must end in .gif or .mp4")


def track_recording(
    input: str | os.PathLike[str],
    ckpt_path: str | os.PathLike[str] | None = None,
    output_dir: str | os.PathLike[str] = "predict_output",
    *,
    tracker: Tracker | None = None,
    camera: dict[str, Any] | CameraSpec | None = None,
    table: str | None = None,
    meshes: str | None = None,
    mesh_every: int = 10,
    video: str | None = "video.gif",
    video_fps: float = 25.0,
    playback_rate: float = 0.1,
    max_video_frames: int = 300,
    gt: dict[str, np.ndarray] | None = None,
    progress: bool = True,
    chunk_events: int = 1 << 18,
    read_options: dict[str, Any] | None = None,
    tracker_options: dict[str, Any] | None = None,
    dense_table: bool = False,
    agreement: bool = True,
) -> TrackOutputs:
    """Track an event recording and write ``<output_dir>/predictions.npz`` (+ table, meshes, video).

    Args:
        input: event file (any format of ``ev2hands.events.readers``; read lazily except npz/text/pickle).
        ckpt_path: training checkpoint (``ev2hands.training.checkpoint``); or pass a ready ``tracker``.
        camera: the recording's camera (``width``, ``height``, ``K`` or ``fx/fy/cx/cy``); default: size and
            intrinsics from the file where stored, else the same-vertical-FoV rule (``docs/tracking.md``).
        table: ``"csv"`` or ``"parquet"`` → ``predictions.csv`` / ``.parquet``: the stored rows, or with
            ``dense_table`` one row per step, no-data spans expanded (memory grows with the time span).
        meshes: ``"ply"``/``"obj"`` → ``meshes/`` (one file per kept frame), ``"glb"`` → ``meshes.glb``;
            every ``mesh_every``-th step with a present hand.
        video: file name in ``output_dir`` (``.gif``/``.mp4``) or None; ``playback_rate`` recording seconds
            per video second (0.1 = 10× slow motion) at ``video_fps``; at most ``max_video_frames``.
        gt: optional ground truth ``{"t_us" (G,), "joints" (G,2,21,3) m, "present" (G,2)}`` for the video.
        tracker_options: keyword arguments of :class:`Tracker` (window rule, smoothing, batch size, ...).
        agreement: measure the label-free agreement of :mod:`ev2hands.predict.agreement` (density lift of
            the present hands' boxes vs a constant prediction's, wild steps) into ``summary.json``.

    Nothing is written unless the whole recording was tracked (each file appears atomically at the end).
    The files form one set: ``completion.json`` (run id, each file's size and sha256) is removed before the
    first and written after the last, so :func:`~ev2hands.predict.outputs.load_predictions` refuses a
    folder a run was killed in (old and new files side by side); stale temporaries of killed runs are
    removed. Long silences are no-data spans, not rows (``predictions.npz`` ``gap_*``, ``docs/tracking.md``).
    """
    from tqdm import tqdm

    input = Path(input)
    output_dir = Path(output_dir)
    _check_output_options(table, meshes, video)
    read_options = dict(read_options or {})
    opts = dict(tracker_options or {})
    stride_us = int(opts.get("stride_us", tracker.stride_us if tracker else 1000))
    keep_every = 0
    if video:
        keep_every = max(1, round(playback_rate * 1e6 / video_fps / stride_us))
    # meshes only for the steps that are exported or drawn (hand model cost)
    need_vertices = math.gcd(max(mesh_every, 1) if meshes else 0, keep_every if video else 0)
    if tracker is None:
        if ckpt_path is None:
            raise ValueError("track_recording needs ckpt_path (a trained checkpoint) or a tracker")
        tracker = Tracker.from_checkpoint(
            ckpt_path, compute_vertices=need_vertices, keep_points_every=keep_every, **opts
        )
        tracker.keep_window_events = agreement
    else:
        if need_vertices:
            old = tracker.compute_vertices
            tracker.compute_vertices = math.gcd(old, need_vertices) if old else need_vertices
        tracker.keep_points_every = keep_every or tracker.keep_points_every
        tracker.keep_window_events = tracker.keep_window_events or agreement
    train_cam = training_camera_spec(tracker.training_camera)

    source: Any = input
    file_K = recording_intrinsics(input) if input.exists() else None
    file_size = None
    if input.suffix.lower() in (".pkl", ".pickle"):
        from ev2hands.events.readers import read_ev2hands_r

        rec = read_ev2hands_r(input, undistort=True)
        source, file_K = rec.stream, rec.camera_matrix
        file_size = (rec.stream.width, rec.stream.height)
    if camera is not None or file_K is not None:
        if file_size is None and camera is None:
            from ev2hands.events.readers import iter_event_chunks

            first = next(iter(iter_event_chunks(input, chunk_events=1, **read_options)), None)
            file_size = None if first is None else (first.width, first.height)
        tracker.recording_camera = camera_from_config(camera, train_cam, file_size, file_K)
    else:
        tracker.recording_camera = None  # from the stream's size at the first chunk
    intrinsics = _intrinsics_source(camera, file_K)

    acc = PredictionAccumulator()
    agree = AgreementAccumulator() if agreement else None
    points: dict[int, np.ndarray] = {}
    kept_vertices: dict[int, np.ndarray] = {}
    mesh_rows: list[tuple[int, np.ndarray, np.ndarray]] = []
    t_first = t_last = None
    wall0 = time.perf_counter()
    bar = tqdm(desc=f"tracking {input.name}", unit="win", disable=not progress, dynamic_ncols=True)
    try:
        kw = (
            read_options
            if not isinstance(source, type(None)) and isinstance(source, (str, os.PathLike))
            else {}
        )
        for batch in tracker.run_batches(source, chunk_events=chunk_events, **kw):
            acc.add(batch)
            if agree is not None:
                agree.add(batch)
            if t_first is None and len(batch):
                t_first = int(batch.t_us[0]) - tracker.window_us
            if len(batch):
                t_last = int(batch.t_us[-1])
            if video and batch.vertices is not None:
                for i in np.flatnonzero(batch.index % keep_every == 0):
                    k = int(batch.index[i])
                    if len(kept_vertices) >= max_video_frames:
                        break
                    kept_vertices[k] = batch.vertices[i]
                    if k in batch.points:
                        points[k] = batch.points[k]
            if meshes and batch.vertices is not None:
                sel = np.flatnonzero((batch.index % max(mesh_every, 1) == 0) & batch.present.any(1))
                for i in sel:
                    mesh_rows.append((int(batch.t_us[i]), batch.vertices[i], batch.present[i]))
            bar.update(len(batch))
            wall = time.perf_counter() - wall0
            if t_first is not None and t_last is not None and wall > 0:
                bar.set_postfix(rtf=f"{(t_last - t_first) * 1e-6 / wall:.2f}x", refresh=False)
    finally:
        bar.close()
    if acc.num_steps == 0:
        raise ValueError(
            f"{input}: the recording holds no events (or too few for one window); nothing to track"
        )
    wall = time.perf_counter() - wall0
    t0 = time.perf_counter()
    arrays = acc.arrays(tracker._num_pca)
    run_id, previous = begin_output_set(output_dir)  # from here on the folder reads as incomplete
    meta = {
        "run_id": run_id,
        "input": str(input),
        "ckpt_path": None if ckpt_path is None else str(ckpt_path),
        "representation": tracker.representation,
        "training_camera": train_cam.as_dict(),
        "recording_camera": (tracker.recording_camera or train_cam).as_dict(),
        "camera_mapping": "u_train = K_train K_rec^-1 (u_rec + 0.5); joints in the recording camera frame",
        "window_us": tracker.window_us,
        "stride_us": tracker.stride_us,
        "min_events": tracker.min_events,
        "min_valid_events": tracker.min_valid_events,
        "max_span_us": tracker.max_span_us,
        "max_event_age_us": tracker.max_event_age_us,
        "presence": [tracker.presence_off, tracker.presence_on],
        "tta": tracker.tta,
        "smoothing": asdict(tracker.smoothing),
        "hands": ["left", "right"],
        "num_dropped_events": tracker.mapping.num_dropped if tracker.mapping else 0,
        "intrinsics": intrinsics,
    }
    out = TrackOutputs(output_dir=output_dir, predictions=output_dir / "predictions.npz", run_id=run_id)
    if table:
        rows = {**expand_gaps({**arrays, "meta": meta}), "meta": meta} if dense_table else arrays
        out.table = write_predictions_table(output_dir / f"predictions.{table}", rows, table)
    if meshes and mesh_rows:
        t_m = np.array([r[0] for r in mesh_rows])
        v_m = np.stack([r[1] for r in mesh_rows])
        p_m = np.stack([r[2] for r in mesh_rows])
        target = output_dir / ("meshes.glb" if meshes == "glb" else "meshes")
        out.meshes = write_meshes(target, t_m, v_m, p_m, meshes)
    if video:
        frames = _frames_for_video(tracker, arrays, points, kept_vertices, gt, acc.index())
        if frames:
            from .video import write_video

            out.video = write_video(output_dir / video, frames, video_fps)
    write_predictions_npz(out.predictions, arrays, meta)
    tracker.timings["writing"] += time.perf_counter() - t0

    valid = arrays["valid"]
    out.num_steps = acc.num_steps
    out.num_gap_steps = int(arrays["gap_steps"].sum())
    out.num_valid = int(valid.sum())
    if out.num_valid:
        pres = arrays["present"][valid]
        out.present_rate = (float(pres[:, 0].mean()), float(pres[:, 1].mean()))
        out.any_present_rate = float(pres.any(1).mean())
    out.wall_s = wall
    out.windows_per_s = len(valid) / wall if wall > 0 else 0.0  # windows tracked as rows
    span_s = out.num_steps * tracker.stride_us * 1e-6
    out.realtime_factor = span_s / wall if wall > 0 else 0.0
    out.timings = {k: tracker.timings[k] for k in STAGES}
    out.num_dropped_events = meta["num_dropped_events"]
    out.model = checkpoint_label(ckpt_path) if ckpt_path is not None else "a given Tracker"
    out.intrinsics = intrinsics
    out.tta = meta["tta"]
    out.recording_camera = meta["recording_camera"]
    if agree is not None:
        out.agreement = agree.summary(arrays, tracker.training_camera, tracker.recording_camera or train_cam)
    out.completion = output_dir / "completion.json"
    summary = json.dumps(asdict(out), default=str, indent=1)
    atomic_file(output_dir / "summary.json", lambda tmp: tmp.write_text(summary))
    written = [p.name for p in (out.predictions, out.table, out.meshes, out.video) if p is not None]
    finish_output_set(output_dir, run_id, [*written, "summary.json"], previous)
    return out


@dataclass
class SyntheticRecording:
    """A synthetic test sequence as a recording: ``events_path`` (an ``.h5`` event file with ``camera/K``)
    and its ground truth ``gt`` = ``{"t_us" (G,), "joints" (G,2,21,3) m, "present" (G,2)}``."""

    events_path: Path
    gt: dict[str, np.ndarray]
    action: str
    sequence: int


def synthetic_test_recording(
    dataset_root: str | os.PathLike[str],
    output_dir: str | os.PathLike[str],
    split: str = "test",
    sequence: int = 0,
) -> SyntheticRecording:
    """Cut sequence ``sequence`` (counted over the split's shards in manifest order) out of a synthetic
    dataset into ``<output_dir>/recording.h5`` (x, y, t, p + ``camera/K``) and return it with its GT."""
    import h5py

    from ev2hands._hdf5 import check_hdf5_self_contained
    from ev2hands.events.readers import write_events
    from ev2hands.events.stream import EventStream

    root = Path(dataset_root)
    manifest_path = root / "manifest.json"
    if not manifest_path.exists():
        raise FileNotFoundError(
            f"{manifest_path}: no synthetic dataset here (python -m ev2hands.generate ...)"
        )
    manifest = json.loads(manifest_path.read_text())
    shards = manifest.get("splits", {}).get(split) or []
    if not shards:
        raise ValueError(f"{manifest_path}: split {split!r} has no shards")
    remaining = int(sequence)
    for shard in shards:
        with h5py.File(root / shard, "r") as fh:
            check_hdf5_self_contained(fh, root / shard)
            ev_off = fh["sequences/event_offset"][()]
            gt_off = fh["sequences/gt_offset"][()]
            if remaining >= len(ev_off) - 1:
                remaining -= len(ev_off) - 1
                continue
            s = remaining
            e0, e1, g0, g1 = int(ev_off[s]), int(ev_off[s + 1]), int(gt_off[s]), int(gt_off[s + 1])
            K = np.asarray(fh["camera/K"][()], np.float64)
            width, height = int(fh["camera/K"].attrs["width"]), int(fh["camera/K"].attrs["height"])
            stream = EventStream.from_arrays(
                fh["events/x"][e0:e1], fh["events/y"][e0:e1], fh["events/t"][e0:e1], fh["events/p"][e0:e1],
                width=width, height=height, source=str(root / shard),
            )  # fmt: skip
            gt = {
                "t_us": fh["gt/t"][g0:g1].astype(np.int64),
                "joints": fh["gt/joints"][g0:g1].astype(np.float32),
                "present": fh["gt/present"][g0:g1].astype(bool),
            }
            action_idx = int(fh["sequences/action"][s])
        out = Path(output_dir) / "recording.h5"
        write_events(out, stream)

        def add_k(
            tmp: Path, out: Path = out, K: np.ndarray = K, width: int = width, height: int = height
        ) -> None:
            import shutil

            shutil.copyfile(out, tmp)
            with h5py.File(tmp, "a") as fh:
                ds = fh.require_group("camera").create_dataset("K", data=K)
                ds.attrs["width"], ds.attrs["height"] = width, height

        atomic_file(out, add_k)
        actions = manifest.get("actions", [])
        action = actions[action_idx] if 0 <= action_idx < len(actions) else str(action_idx)
        return SyntheticRecording(out, gt, action, int(sequence))
    raise ValueError(f"{manifest_path}: split {split!r} has fewer than {int(sequence) + 1} sequences")
