"""Datasets over real recordings with 3D joint GT: Ev2Hands-R pickles and AEDAT4 files with a GT ``.npz``.

Recordings and subjects are found from file names: ``subject_1_event.pickle`` is recording ``subject_1`` of
subject 1, ``hands_2_event.pickle`` is recording ``hands_2`` of subject 2 (``<prefix>_<id>[_event].<ext>``).

AEDAT4 ground truth: ``<stem>.npz`` next to ``<stem>.aedat4`` with ``t_us (F,)`` int64 frame times on the
events' clock, ``joints (F, 2, 21, 3)`` float metres (camera frame, [left, right], NaN or all-zero for an
absent hand), ``K (3, 3)`` intrinsics and optionally ``dist (k,)`` OpenCV distortion and ``present (F, 2)``.
"""

from __future__ import annotations

import os
import re
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ev2hands.events.readers import EventReaderWarning
from ev2hands.events.stream import EventStream

from .base import WindowDataset, progress
from .encode import check_representation, encode_window
from .synthetic import Augment
from .targets import hands_present, nearest_frame, project_joints
from .windows import WindowIndex, sequence_windows

__all__ = [
    "RECORDING_SUFFIXES",
    "RealEventsDataset",
    "Recording",
    "find_recordings",
    "load_recording",
    "parse_recording_name",
    "scan_recording",
    "select_recordings",
]

RECORDING_SUFFIXES = (".pickle", ".pkl", ".aedat4")
_NAME_RE = re.compile(r"^(?P<name>(?P<prefix>[A-Za-z]+)_(?P<id>\d+))(?:_event)?$")
GT_FIELDS_NPZ = ("t_us", "joints", "K")


@dataclass(frozen=True)
class Recording:
    """One real recording and its GT.

    Attributes:
        name, subject: recording name (``subject_1``) and subject id (``1``; ``None`` when the name has none).
        stream: events (undistorted when asked for and ``dist`` is known).
        frame_t_us: ``(F,)`` float64 frame times (µs), NaN where unknown.
        joints: ``(F, 2, 21, 3)`` float32 metres, zero for absent hands; ``present`` ``(F, 2)`` bool.
        K: ``(3, 3)`` float64 intrinsics; ``dist`` distortion coefficients (may be empty).
    """

    name: str
    subject: int | None
    path: Path
    stream: EventStream
    frame_t_us: np.ndarray
    joints: np.ndarray
    present: np.ndarray
    K: np.ndarray
    dist: np.ndarray


def parse_recording_name(path: str | os.PathLike[str]) -> tuple[str, int | None]:
    """``(name, subject)`` of a recording file: ``hands_2_event.pickle`` → ``("hands_2", 2)``."""
    stem = Path(path).stem
    match = _NAME_RE.match(stem)
    if match is None:
        return stem.removesuffix("_event"), None
    return match["name"], int(match["id"])


def find_recordings(root: str | os.PathLike[str]) -> list[Path]:
    """Recording files (``*.pickle``, ``*.pkl``, ``*.aedat4``) directly inside ``root``, sorted by name."""
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"real dataset folder {root} does not exist")
    return sorted(p for p in root.iterdir() if p.is_file() and p.suffix.lower() in RECORDING_SUFFIXES)


def select_recordings(paths: Sequence[Path], subjects: Sequence[int | str], where: str = "") -> list[Path]:
    """Recordings of the given subjects: an ``int`` matches the subject id, a ``str`` the recording name.

    Raises ``ValueError`` naming the subject when no file matches one of them.
    """
    chosen: list[Path] = []
    parsed = [(p, *parse_recording_name(p)) for p in paths]
    for subject in subjects:
        if isinstance(subject, str) and not subject.isdigit():
            hits = [p for p, name, _ in parsed if name == subject]
        else:
            hits = [p for p, _, sid in parsed if sid == int(subject)]
        if not hits:
            known = sorted({f"{name} (subject {sid})" for _, name, sid in parsed})
            found = known or "no recordings"
            raise ValueError(f"{where}no recording for subject {subject!r}; found: {found}")
        chosen.extend(h for h in hits if h not in chosen)
    return chosen


_Loaded = tuple[EventStream, np.ndarray, np.ndarray, Any, Any]


def _load_pickle_recording(path: Path, undistort: bool) -> _Loaded:
    from ev2hands.events.readers import read_ev2hands_r

    rec = read_ev2hands_r(path, undistort=undistort)
    frame_t = np.asarray(rec.frame_times_us, dtype=np.float64)
    return rec.stream, frame_t, np.asarray(rec.joints, dtype=np.float32), rec.camera_matrix, rec.dist


def _load_aedat4_recording(path: Path, undistort: bool) -> _Loaded:
    from ev2hands.events import read_events
    from ev2hands.events.readers.undistort import undistort_events

    gt_path = path.with_suffix(".npz")
    if not gt_path.is_file():
        raise FileNotFoundError(f"{path}: ground-truth file {gt_path} not found (format: docs/data.md)")
    from ev2hands.events.readers.numpy_io import check_numpy_sizes

    check_numpy_sizes(gt_path)  # a corrupt header must not trigger a giant allocation
    with np.load(gt_path, allow_pickle=False) as gt:
        missing = [key for key in GT_FIELDS_NPZ if key not in gt.files]
        if missing:
            raise ValueError(f"{gt_path}: missing field(s) {missing}; expected {list(GT_FIELDS_NPZ)}")
        frame_t = np.asarray(gt["t_us"], dtype=np.float64)
        joints = np.asarray(gt["joints"], dtype=np.float32)
        K = np.asarray(gt["K"], dtype=np.float64)
        dist = np.asarray(gt["dist"], dtype=np.float64) if "dist" in gt.files else np.zeros(0)
        present = np.asarray(gt["present"], dtype=bool) if "present" in gt.files else None
    if frame_t.ndim != 1 or joints.shape != (len(frame_t), 2, 21, 3):
        raise ValueError(
            f"{gt_path}: 'joints' must have shape (F, 2, 21, 3) with F = len('t_us') = {len(frame_t)}, "
            f"got {joints.shape}"
        )
    if present is not None:
        if present.shape != (len(frame_t), 2):
            raise ValueError(f"{gt_path}: 'present' must have shape ({len(frame_t)}, 2), got {present.shape}")
        joints = np.where(present[..., None, None], joints, np.nan).astype(np.float32)
    stream = read_events(path)
    if undistort and dist.size and np.any(dist != 0):
        stream, kept = undistort_events(stream, K, dist)
        dropped = int(np.count_nonzero(~kept))
        if dropped:
            warnings.warn(
                f"{path}: undistortion with {gt_path.name}'s 'dist' moved {dropped} event(s) outside the "
                "sensor; they were dropped",
                EventReaderWarning,
                stacklevel=3,
            )
    return stream, frame_t, joints, K, dist


def load_recording(path: str | os.PathLike[str], undistort: bool = True) -> Recording:
    """Load one recording (pickle or AEDAT4 + ``.npz``) with frame times, joints (metres) and intrinsics."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix in (".pickle", ".pkl"):
        stream, frame_t, joints, K, dist = _load_pickle_recording(path, undistort)
    elif suffix == ".aedat4":
        stream, frame_t, joints, K, dist = _load_aedat4_recording(path, undistort)
    else:
        raise ValueError(f"{path}: unsupported recording type {suffix!r}; expected {RECORDING_SUFFIXES}")
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3):
        raise ValueError(f"{path}: camera matrix 'K' must have shape (3, 3), got {K.shape}")
    if joints.ndim != 4 or joints.shape[1:] != (2, 21, 3):
        raise ValueError(f"{path}: 'joints' must have shape (F, 2, 21, 3), got {joints.shape}")
    present = hands_present(joints)
    joints = np.where(present[..., None, None], np.nan_to_num(joints), 0.0).astype(np.float32)
    name, subject = parse_recording_name(path)
    dist = np.zeros(0) if dist is None else np.asarray(dist, dtype=np.float64).ravel()
    return Recording(name, subject, path, stream, frame_t, joints, present, K, dist)


#: What :func:`scan_recording` checks, as the data CLI reports it.
SCAN_CHECKS = (
    "every event: 0 <= x < width, 0 <= y < height (raw sensor coordinates, before undistortion), t >= 0 and "
    "non-decreasing, p in {0, 1} (pickles) or {-1, +1}, frame_index in 0..F-1 (pickles); "
    "every GT frame: joints finite or marked absent"
)


def _scan_pickle(path: Path) -> tuple[int, int]:
    from ev2hands.events.readers.ev2hands_r import DEFAULT_HEIGHT, DEFAULT_WIDTH, load_pickle

    data = load_pickle(path)
    rec = _load_pickle_recording(path, undistort=False)  # structure, dtypes and NaN checks of the reader
    events = np.asarray(data["events"])
    camera = data.get("camera") if isinstance(data.get("camera"), dict) else {}
    width = int(data.get("width", camera.get("width", DEFAULT_WIDTH)))
    height = int(data.get("height", camera.get("height", DEFAULT_HEIGHT)))
    num_frames = len(rec[2])
    for column, name, low, high in ((0, "x", 0, width - 1), (1, "y", 0, height - 1), (4, "frame_index", 0,
                                    num_frames - 1), (2, "t", 0, None)):  # fmt: skip
        values = events[:, column]
        bad = np.flatnonzero((values < low) | (values > high if high is not None else False))
        if len(bad):
            want = f"{low}..{high}" if high is not None else f">= {low}"
            raise ValueError(
                f"{path}: field 'events[:, {column}]' ({name}) holds {values[bad[0]]} at event "
                f"{int(bad[0])}, expected {want}"
            )
    steps_back = np.flatnonzero(np.diff(events[:, 2]) < 0)
    if len(steps_back):
        raise ValueError(
            f"{path}: field 'events[:, 2]' (t) steps backwards at event {int(steps_back[0]) + 1}"
        )
    bad_p = np.flatnonzero((events[:, 3] != 0) & (events[:, 3] != 1))
    if len(bad_p):
        raise ValueError(
            f"{path}: field 'events[:, 3]' (p) holds {events[bad_p[0], 3]} at event {int(bad_p[0])}, "
            "expected 0 (OFF) or 1 (ON)"
        )
    return len(events), num_frames


def _scan_aedat4(path: Path) -> tuple[int, int]:
    from ev2hands.events import read_events

    stream = read_events(path, out_of_bounds="raise", sort=False)  # raises on out-of-sensor or unsorted
    if len(stream) and int(stream.t[0]) < 0:
        raise ValueError(f"{path}: field 't' holds {int(stream.t[0])} µs at event 0, expected t >= 0")
    _, frame_t, _, _, _ = _load_aedat4_recording(path, undistort=False)
    return len(stream), len(frame_t)


def scan_recording(path: str | os.PathLike[str]) -> tuple[int, int]:
    """Check every event and GT value of one recording (:data:`SCAN_CHECKS`) without repairing anything;
    returns ``(num_events, num_frames)``. Raises ``ValueError`` naming the file, the field and the first bad
    value (where reading for training would drop or re-sort events with a warning)."""
    path = Path(path)
    suffix = path.suffix.lower()
    with warnings.catch_warnings():
        warnings.simplefilter("error", EventReaderWarning)  # a repair the reader would make is an error here
        try:
            if suffix in (".pickle", ".pkl"):
                counts = _scan_pickle(path)
            elif suffix == ".aedat4":
                counts = _scan_aedat4(path)
            else:
                raise ValueError(
                    f"{path}: unsupported recording type {suffix!r}; expected {RECORDING_SUFFIXES}"
                )
        except EventReaderWarning as warning:
            raise ValueError(f"{path}: {warning} (verify=full accepts no repairs)") from None
    return counts


class RealEventsDataset(WindowDataset):
    """Time windows of real recordings with 3D/2D joint targets at each window's end.

    Windows: ``window_us`` long every ``stride_us`` and at least ``min_events`` events (the Ev2Hands-R rule;
    see :func:`ev2hands.events.windows.window_bounds`). Target: the GT frame whose time is nearest to the
    window's ``t_end_us`` (pickles: ``frame_times_us`` of :func:`ev2hands.events.readers.read_ev2hands_r`,
    a least-squares line through the first event time of every frame index); windows farther than
    ``max_frame_offset_us`` (default: the median frame period) from every frame are dropped and counted in
    ``num_unmatched_windows``.
    2D targets come from the recording's own ``K``. No MANO parameters and no segmentation labels.

    ``show_progress`` shows a progress bar (stderr) while several recordings load.

    ``__getitem__`` is a pure function of ``(index, seed)`` (and the epoch when ``train=True``). Recordings
    are held in memory (shared with forked workers); they are left out of the pickled state and reloaded on
    first use in a spawned worker.
    """

    def __init__(
        self,
        recordings: Sequence[str | os.PathLike[str]],
        representation: str = "ec",
        window_us: int = 2000,
        stride_us: int = 1000,
        min_events: int | None = 2048,
        num_points: int = 2048,
        counts: str = "raw",
        undistort: bool = True,
        augment: Augment | None = None,
        seed: int = 0,
        train: bool = False,
        max_frame_offset_us: float | None = None,
        lnes_window_us: int = 100_000,
        show_progress: bool = True,
    ) -> None:
        check_representation(representation)
        self.paths = [Path(p) for p in recordings]
        if not self.paths:
            raise ValueError("RealEventsDataset needs at least one recording")
        self.representation = representation
        self.num_points = int(num_points)
        self.counts = counts
        self.undistort = bool(undistort)
        self.augment = augment
        self.seed = int(seed)
        self.train = bool(train)
        self.lnes_window_us = int(lnes_window_us)
        self.window = "time"
        self.window_us = int(window_us)
        self.min_events = None if min_events is None else int(min_events)
        self.epoch = 0
        self._recordings: dict[int, Recording] = {}
        parts = []
        self.num_unmatched_windows = 0
        self.names: list[str] = []
        self.subjects: list[int | None] = []
        for number, path in enumerate(progress(self.paths, "loading recordings", "file", show_progress)):
            rec = load_recording(path, undistort=self.undistort)
            self._recordings[number] = rec
            self.names.append(rec.name)
            self.subjects.append(rec.subject)
            part = self._index_recording(number, rec, window_us, stride_us, min_events, max_frame_offset_us)
            parts.append(part)
        self.index = WindowIndex.concatenate(parts)
        if not len(self.index):
            raise ValueError(f"no windows with a GT frame in recordings {[str(p) for p in self.paths]}")

    def _index_recording(
        self,
        number: int,
        rec: Recording,
        window_us: int,
        stride_us: int,
        min_events: int | None,
        max_frame_offset_us: float | None,
    ) -> WindowIndex:
        t = rec.stream.t
        start, end, t_end, num_empty = sequence_windows(t, "time", window_us, stride_us, min_events)
        if self.representation == "lnes":
            start = np.minimum(start, np.searchsorted(rec.stream.t, t_end - self.lnes_window_us, side="left"))
        known = np.flatnonzero(np.isfinite(rec.frame_t_us))
        if not len(known):
            raise ValueError(f"{rec.path}: no GT frame has a known time (no event has a valid frame index)")
        order = known[np.argsort(rec.frame_t_us[known], kind="stable")]
        frame_t = rec.frame_t_us[order]
        nearest = nearest_frame(frame_t, t_end)
        offset = np.abs(frame_t[nearest] - t_end)
        limit = max_frame_offset_us
        if limit is None:
            limit = float(np.median(np.diff(frame_t))) if len(frame_t) > 1 else float(window_us)
        keep = offset <= limit
        self.num_unmatched_windows += int(np.count_nonzero(~keep))
        n = int(np.count_nonzero(keep))
        return WindowIndex(
            source=np.full(n, number, np.int32),
            sequence=np.zeros(n, np.int32),
            start=start[keep],
            end=end[keep],
            t_end_us=t_end[keep],
            target=order[nearest[keep]],
            num_empty=num_empty,
        )

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_recordings"] = {}
        return state

    def recording(self, number: int) -> Recording:
        """Recording ``number`` (loaded on first use in this process)."""
        rec = self._recordings.get(number)
        if rec is None:
            rec = load_recording(self.paths[number], undistort=self.undistort)
            self._recordings[number] = rec
        return rec

    def __getitem__(self, index: int | tuple[int, int]) -> dict[str, Any]:
        """Item ``index`` (or ``(epoch, index)`` from :class:`~ev2hands.data.datamodules.EpochSampler`)."""
        i, seed = self.resolve(index)
        number = int(self.index.source[i])
        rec = self.recording(number)
        s, e, frame = int(self.index.start[i]), int(self.index.end[i]), int(self.index.target[i])
        t_end = int(self.index.t_end_us[i])
        stream = self.training_events(rec.stream.t, lambda i0, i1: rec.stream[i0:i1], 0, s, e, t_end, seed)
        events, _ = encode_window(
            stream.x, stream.y, stream.t, stream.p, rec.stream.width, rec.stream.height,
            representation=self.representation, num_points=self.num_points, counts=self.counts, seed=seed,
            lnes_window_us=self.lnes_window_us, t_end_us=t_end,
        )  # fmt: skip
        present = rec.present[frame].copy()
        joints = rec.joints[frame].copy()
        return {
            "events": torch.from_numpy(events),
            "joints": torch.from_numpy(joints),
            "present": torch.from_numpy(present),
            "joints_2d": torch.from_numpy(project_joints(joints, rec.K, present)),
            "K": torch.from_numpy(rec.K.astype(np.float32)),
            "t_end_us": t_end,
            "index": i,
            "recording": rec.name,
            "subject": rec.subject,
            "frame": frame,
            "has_mano": False,
            "has_seg": False,
        }
