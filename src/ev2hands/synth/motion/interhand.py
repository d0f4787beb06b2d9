"""InterHand2.6M MANO annotations → camera-frame :class:`MotionSequence`s at any frame rate.

Files (InterHand2.6M release layout):

* ``InterHand2.6M_<split>_MANO_NeuralAnnot.json``: ``{capture_id: {frame_idx: {"right": {"pose": [48],
  "shape": [10], "trans": [3]}, "left": {...} | null}}}`` — ``pose`` = 3 root + 45 finger axis-angles
  (world frame, fitted with ``flat_hand_mean=False``, i.e. the 45 finger values are offsets from MANO's
  ``hands_mean``), ``trans`` in metres.
* ``InterHand2.6M_<split>_camera.json``: ``{capture_id: {"campos": {cam: [3] mm}, "camrot": {cam: 3×3},
  "focal": {cam: [2]}, "princpt": {cam: [2]}}}``; world → camera ``X_cam = R (X_world − campos/1000)``.
* optional ``InterHand2.6M_<split>_data.json`` (COCO-style, ``images`` entries with ``capture``,
  ``frame_idx``, ``seq_name``): sequence names to split captures exactly.

Timing assumption: ``frame_idx`` counts frames of the capture's 30 fps video; the 5 fps subset keeps every
6th frame. Keyframe time = ``(frame_idx − first frame of the sequence) / 30`` s. A capture is split into
sequences at sequence-name changes (when ``data.json`` is given) and wherever consecutive annotated frames
are more than ``max_frame_step`` (default 6) apart; interpolation never crosses a split. Each hand is
interpolated on the **common** time grid from its own keyframes; it is ``present`` only between two of its
keyframes at most ``max_hand_gap_frames`` (default 6) apart, so a missing annotation is never invented.

Interpolation: all 16 joint rotations (camera-frame root + 15 absolute finger rotations ``offset +
hands_mean``) by per-joint quaternion slerp; shape and translation by cubic splines. The finger rotations are
then turned into PCA coefficients with the hand model's ``axis_angle_to_pca`` (which subtracts
``hands_mean`` again, so at keyframes the coefficients equal ``offset · inv(hands_components)``, the
official Ev2Hands conversion).
"""

from __future__ import annotations

import itertools
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ev2hands.synth.motion.interpolation import CubicTrack, SlerpTrack, split_at_gaps
from ev2hands.synth.motion.motion import MotionSequence, model_dtype

__all__ = [
    "CAPTURE_FPS",
    "InterHandCamera",
    "InterHandCapture",
    "InterHandMotion",
    "interhand_sequences",
    "load_interhand_cameras",
    "load_interhand_mano",
    "load_interhand_sequence_names",
    "world_to_camera_mano",
]

#: Frame rate of the InterHand2.6M capture videos; ``frame_idx`` counts these frames.
CAPTURE_FPS = 30.0
#: Frame-index step of the 5 fps annotation subset.
ANNOTATION_STEP_FRAMES = 6
_SIDES = ("left", "right")
_FIELDS = {"pose": 48, "shape": 10, "trans": 3}


@dataclass(frozen=True, eq=False)
class InterHandCapture:
    """Annotations of one capture, frames sorted. Hands ordered [left, right].

    Attributes:
        capture_id: capture key of the json.
        frame_idx: ``(N,)`` int64 30 fps frame indices.
        pose: ``(N, 2, 48)`` world-frame axis-angles (root + mean-relative fingers); zeros where absent.
        shape: ``(N, 2, 10)``; trans: ``(N, 2, 3)`` metres; present: ``(N, 2)`` bool.
    """

    capture_id: str
    frame_idx: np.ndarray
    pose: np.ndarray
    shape: np.ndarray
    trans: np.ndarray
    present: np.ndarray


@dataclass(frozen=True, eq=False)
class InterHandCamera:
    """One calibrated camera: ``R (3,3)`` world→camera rotation, ``campos (3,)`` metres, pixel intrinsics."""

    camera_id: str
    R: np.ndarray
    campos: np.ndarray
    focal: np.ndarray
    princpt: np.ndarray

    @property
    def t(self) -> np.ndarray:
        """Translation of ``X_cam = R X_world + t`` in metres."""
        return -self.R @ self.campos

    @property
    def K(self) -> np.ndarray:
        return np.array(
            [[self.focal[0], 0, self.princpt[0]], [0, self.focal[1], self.princpt[1]], [0, 0, 1.0]]
        )


def _read_json(path: str | Path) -> Any:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: InterHand2.6M json not found")
    try:
        with path.open("r", encoding="utf-8") as handle:
            return json.load(handle)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: not valid JSON ({exc})") from exc


def _vector(value: Any, length: int, where: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{where}: expected {length} numbers, got {value!r:.80}") from exc
    if arr.shape != (length,):
        raise ValueError(f"{where}: expected {length} numbers, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{where}: contains NaN or infinite values")
    return arr


def load_interhand_mano(
    path: str | Path, captures: Sequence[str | int] | None = None
) -> dict[str, InterHandCapture]:
    """Read and validate ``InterHand2.6M_<split>_MANO_NeuralAnnot.json`` (optionally only some captures)."""
    path = Path(path)
    data = _read_json(path)
    if not isinstance(data, dict):
        raise ValueError(
            f"{path}: expected an object {{capture_id: {{frame_idx: ...}}}}, got {type(data).__name__}"
        )
    wanted = None if captures is None else {str(c) for c in captures}
    if wanted is not None and not wanted <= set(data):
        raise ValueError(
            f"{path}: capture(s) {sorted(wanted - set(data))} not found; available: {sorted(data)}"
        )
    result: dict[str, InterHandCapture] = {}
    for capture_id, frames in data.items():
        if wanted is not None and capture_id not in wanted:
            continue
        if not isinstance(frames, dict) or not frames:
            raise ValueError(f"{path}: capture {capture_id}: expected a non-empty object of frames")
        try:
            order = sorted(frames, key=int)
        except ValueError as exc:
            raise ValueError(f"{path}: capture {capture_id}: frame keys must be integers ({exc})") from exc
        num = len(order)
        arrays = {name: np.zeros((num, 2, width)) for name, width in _FIELDS.items()}
        present = np.zeros((num, 2), dtype=bool)
        for i, frame_key in enumerate(order):
            frame = frames[frame_key]
            if not isinstance(frame, dict) or not (set(_SIDES) & set(frame)):
                raise ValueError(
                    f"{path}: capture {capture_id}, frame {frame_key}: expected an object with "
                    f"'right' and/or 'left'"
                )
            for side_index, side in enumerate(_SIDES):
                hand = frame.get(side)
                if hand is None:
                    continue
                where = f"{path}: capture {capture_id}, frame {frame_key}, {side}"
                if not isinstance(hand, dict):
                    raise ValueError(f"{where}: expected an object with 'pose', 'shape', 'trans' or null")
                for name, width in _FIELDS.items():
                    if name not in hand:
                        raise ValueError(f"{where}: missing field '{name}'")
                    arrays[name][i, side_index] = _vector(hand[name], width, f"{where}, field '{name}'")
                present[i, side_index] = True
        result[capture_id] = InterHandCapture(
            capture_id,
            np.array([int(k) for k in order], dtype=np.int64),
            arrays["pose"],
            arrays["shape"],
            arrays["trans"],
            present,
        )
    return result


def load_interhand_cameras(path: str | Path) -> dict[str, dict[str, InterHandCamera]]:
    """Read ``InterHand2.6M_<split>_camera.json`` → ``{capture_id: {camera_id: InterHandCamera}}``."""
    path = Path(path)
    data = _read_json(path)
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected an object {{capture_id: {{campos, camrot, focal, princpt}}}}")
    result: dict[str, dict[str, InterHandCamera]] = {}
    for capture_id, entry in data.items():
        where = f"{path}: capture {capture_id}"
        if not isinstance(entry, dict):
            raise ValueError(f"{where}: expected an object with campos, camrot, focal, princpt")
        for key in ("campos", "camrot", "focal", "princpt"):
            if not isinstance(entry.get(key), dict):
                raise ValueError(f"{where}: missing field '{key}' ({{camera_id: values}})")
        cameras = {}
        for camera_id in entry["campos"]:
            for key in ("camrot", "focal", "princpt"):
                if camera_id not in entry[key]:
                    raise ValueError(f"{where}, camera {camera_id}: missing in field '{key}'")
            cam_where = f"{where}, camera {camera_id}"
            rot = _vector(
                np.asarray(entry["camrot"][camera_id], dtype=object).ravel().tolist(),
                9,
                f"{cam_where}, field 'camrot'",
            ).reshape(3, 3)
            if not np.allclose(rot @ rot.T, np.eye(3), atol=1e-4) or np.linalg.det(rot) < 0:
                raise ValueError(f"{cam_where}, field 'camrot': not a rotation matrix")
            cameras[camera_id] = InterHandCamera(
                camera_id=camera_id,
                R=rot,
                campos=_vector(entry["campos"][camera_id], 3, f"{cam_where}, field 'campos'") / 1000.0,
                focal=_vector(entry["focal"][camera_id], 2, f"{cam_where}, field 'focal'"),
                princpt=_vector(entry["princpt"][camera_id], 2, f"{cam_where}, field 'princpt'"),
            )
        result[capture_id] = cameras
    return result


def load_interhand_sequence_names(path: str | Path) -> dict[tuple[str, int], str]:
    """``(capture_id, frame_idx) → seq_name`` from ``InterHand2.6M_<split>_data.json`` (its ``images``)."""
    path = Path(path)
    data = _read_json(path)
    images = data.get("images") if isinstance(data, dict) else None
    if not isinstance(images, list):
        raise ValueError(f"{path}: expected an object with an 'images' list")
    names: dict[tuple[str, int], str] = {}
    for i, image in enumerate(images):
        try:
            names[(str(image["capture"]), int(image["frame_idx"]))] = str(image["seq_name"])
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(
                f"{path}: images[{i}]: needs 'capture', 'frame_idx', 'seq_name' ({exc!r})"
            ) from exc
    return names


def _affine_pca_map(model: Any, num_pca_comps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``axis_angle_to_pca`` as ``c = θ @ W + b`` (θ: 45 absolute finger axis-angles) and ``hands_mean``."""
    import torch

    dtype = model_dtype(model)
    with torch.no_grad():
        probe = torch.cat([torch.zeros(1, 45, dtype=dtype), torch.eye(45, dtype=dtype)])
        coeffs = model.axis_angle_to_pca(probe).double().numpy()
        mean = model.pca_to_axis_angle(torch.zeros(1, num_pca_comps, dtype=dtype)).double().numpy()[0]
    bias = coeffs[0]
    return coeffs[1:] - bias, bias, mean


def world_to_camera_mano(
    models: Sequence[Any],
    global_orient: np.ndarray,
    transl: np.ndarray,
    betas: np.ndarray,
    R: np.ndarray,
    t: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Both hands' root parameters ``(N,2,3)`` (shapes ``betas (N,2,10)``) in the frame ``X' = R X + t``.

    One implementation for the whole project: each hand goes through its model's
    :meth:`~ev2hands.hands.layer.HandModel.transform_params` (``R_root' = R R_root``, ``transl' = R transl −
    J0 + R J0 + t`` with J0 the shaped rest wrist, MANO's rotation pivot). Returns float64 arrays.
    """
    import torch

    if len(models) != 2:
        raise ValueError(f"models: expected (left_model, right_model), got {len(models)} models")
    roots, transls = [], []
    for side, model in enumerate(models):
        dtype = model_dtype(model)
        with torch.no_grad():
            root, moved = model.transform_params(
                torch.as_tensor(global_orient[:, side], dtype=dtype),
                torch.as_tensor(transl[:, side], dtype=dtype),
                torch.as_tensor(betas[:, side], dtype=dtype),
                torch.as_tensor(R, dtype=dtype),
                torch.as_tensor(t, dtype=dtype),
            )
        roots.append(root.double().numpy())
        transls.append(moved.double().numpy())
    return np.stack(roots, axis=1), np.stack(transls, axis=1)


class InterHandMotion(MotionSequence):
    """One InterHand2.6M sequence seen from one camera, interpolated to any timestamp (real time)."""

    def __init__(
        self,
        *,
        capture_id: str,
        camera_id: str,
        seq_name: str,
        frame_idx: np.ndarray,
        tracks: list[list[tuple[float, float, SlerpTrack, CubicTrack]]],
        pca_map: list[tuple[np.ndarray, np.ndarray, np.ndarray]],
        num_pca_comps: int,
        duration_s: float,
        time_scale: float = 1.0,
        subject_id: int = -1,
    ) -> None:
        super().__init__(
            action="interhand",
            subject_id=subject_id,
            num_pca_comps=num_pca_comps,
            native_duration_s=duration_s,
            time_scale=time_scale,
        )
        self.capture_id = capture_id
        self.camera_id = camera_id
        self.seq_name = seq_name
        self.frame_idx = frame_idx
        self._tracks = tracks
        self._pca_map = pca_map

    @property
    def keyframe_times_us(self) -> np.ndarray:
        """Stamped time of each annotated frame ``(N,)`` int64 µs."""
        offsets = (self.frame_idx - self.frame_idx[0]) / CAPTURE_FPS
        return np.round(offsets * self.time_scale * 1e6).astype(np.int64)

    def _evaluate(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        num = t_s.size
        global_orient = np.zeros((num, 2, 3))
        hand_pose = np.zeros((num, 2, self.num_pca_comps))
        betas = np.zeros((num, 2, 10))
        transl = np.zeros((num, 2, 3))
        present = np.zeros((num, 2), dtype=bool)
        tol = 1e-9
        for side in range(2):
            weights, bias, _ = self._pca_map[side]
            for start, end, rotations, linear in self._tracks[side]:
                inside = (t_s >= start - tol) & (t_s <= end + tol)
                if not inside.any():
                    continue
                rotvecs = rotations(t_s[inside])
                values = linear(t_s[inside])
                global_orient[inside, side] = rotvecs[:, 0]
                hand_pose[inside, side] = rotvecs[:, 1:].reshape(-1, 45) @ weights + bias
                betas[inside, side] = values[:, :10]
                transl[inside, side] = values[:, 10:]
                present[inside, side] = True
        return global_orient, hand_pose, betas, transl, present


def interhand_sequences(
    mano_json: str | Path | dict[str, InterHandCapture],
    camera_json: str | Path | dict,
    capture: str | int,
    camera: str | int,
    *,
    models: Sequence[Any] | None = None,
    num_pca_comps: int = 6,
    data_json: str | Path | None = None,
    max_frame_step: int = ANNOTATION_STEP_FRAMES,
    max_hand_gap_frames: int = ANNOTATION_STEP_FRAMES,
    time_scale: float = 1.0,
) -> list[InterHandMotion]:
    """Camera-frame motion sequences of one capture seen from one camera.

    ``models``: ``(left, right)`` hand models (default: the project's models with ``num_pca_comps``; use the
    real MANO for InterHand2.6M). Returns one :class:`InterHandMotion` per sequence (see module doc for the
    splitting and presence rules); sequences with a single annotated frame are dropped.
    """
    capture_id, camera_id = str(capture), str(camera)
    captures = mano_json if isinstance(mano_json, dict) else load_interhand_mano(mano_json, [capture_id])
    cameras = camera_json if isinstance(camera_json, dict) else load_interhand_cameras(camera_json)
    if capture_id not in captures:
        raise ValueError(f"capture {capture_id} not in the MANO annotations (available: {sorted(captures)})")
    if capture_id not in cameras or camera_id not in cameras[capture_id]:
        raise ValueError(f"camera {camera_id} of capture {capture_id} not in the camera json")
    if max_frame_step < 1 or max_hand_gap_frames < 1:
        raise ValueError("max_frame_step and max_hand_gap_frames must be ≥ 1 frame")
    if models is None:
        from ev2hands.synth.dataset.pipeline import load_hand_models

        models = load_hand_models(int(num_pca_comps))
    if any(getattr(model, "flat_hand_mean", False) for model in models):
        raise ValueError(
            "models: InterHand2.6M finger poses are offsets from MANO's hands_mean, which a "
            "flat_hand_mean=True model does not hold; use flat_hand_mean=False models"
        )
    cap = captures[capture_id]
    cam = cameras[capture_id][camera_id]
    names = load_interhand_sequence_names(data_json) if data_json is not None else {}

    # Camera-frame root and translation at every keyframe; absolute finger rotations.
    root_cam, transl_cam = world_to_camera_mano(models, cap.pose[..., :3], cap.trans, cap.shape, cam.R, cam.t)
    pca_map = [_affine_pca_map(model, int(num_pca_comps)) for model in models]
    fingers_abs = cap.pose[..., 3:] + np.stack([pca_map[0][2], pca_map[1][2]])[None]
    rotvecs = np.concatenate(
        [root_cam[..., None, :], fingers_abs.reshape(*fingers_abs.shape[:2], 15, 3)], axis=2
    )
    linear = np.concatenate([cap.shape, transl_cam], axis=-1)

    seq_labels = [names.get((capture_id, int(f)), "") for f in cap.frame_idx]
    groups: list[np.ndarray] = []
    label_runs = split_at_gaps(np.cumsum([0] + [a != b for a, b in itertools.pairwise(seq_labels)]), 0)
    for run in label_runs:
        groups.extend(run[sub] for sub in split_at_gaps(cap.frame_idx[run], max_frame_step))
    sequences = []
    for group in groups:
        frames = cap.frame_idx[group]
        if frames.size < 2:
            continue
        key_t = (frames - frames[0]) / CAPTURE_FPS
        tracks: list[list[tuple[float, float, SlerpTrack, CubicTrack]]] = [[], []]
        for side in range(2):
            have = np.flatnonzero(cap.present[group, side])
            for run in split_at_gaps(frames[have], max_hand_gap_frames):
                if run.size < 2:
                    continue  # an isolated keyframe: no interval to be present in (no one-sample flash)
                idx = group[have[run]]
                times = key_t[have[run]]
                tracks[side].append(
                    (
                        float(times[0]),
                        float(times[-1]),
                        SlerpTrack(times, rotvecs[idx, side]),
                        CubicTrack(times, linear[idx, side]),
                    )
                )
        sequences.append(
            InterHandMotion(
                capture_id=capture_id,
                camera_id=camera_id,
                seq_name=seq_labels[group[0]],
                frame_idx=frames,
                tracks=tracks,
                pca_map=pca_map,
                num_pca_comps=int(num_pca_comps),
                duration_s=float(key_t[-1]),
                time_scale=time_scale,
            )
        )
    return sequences
