"""Ev2Hands-R recordings: one pickle per recording (layout of the official data set, see
``ev2hands_official.md`` §6.2).

Required keys:

* ``events``: (N, 5) array ``x, y, t (µs), p (== 1 is ON, anything else OFF), frame_index``;
* ``joints``: (F, 2, 21, 3) mocap joints in **mm**, hands ordered [left, right];
* ``camera``: dict with ``camera_matrix`` (3, 3) and ``dist`` (OpenCV order, 4/5/8/12 values); other
  entries (``projection_matrix``) are ignored.

Optional: ``width``/``height`` (top level or in ``camera``); default 346 × 260 (DAVIS346).

Pickles are unpickled with the project's restricted unpickler (:mod:`ev2hands._safe_pickle`), which only
builds numpy arrays and plain containers and refuses every other global before calling anything
(``trusted=True`` uses the standard unpickler — it runs any code in the file; only for files you made).
"""

from __future__ import annotations

import os
import pickle
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..._safe_pickle import restricted_load
from ..stream import EventStream
from ._common import check_coordinates, convert_time, finalize_events, warn
from .undistort import undistort_events

__all__ = ["Ev2HandsRRecording", "load_pickle", "read_ev2hands_r", "read_ev2hands_r_events"]

DEFAULT_WIDTH, DEFAULT_HEIGHT = 346, 260


def load_pickle(path: str | os.PathLike[str], trusted: bool = False) -> Any:
    """Unpickle ``path`` with the project's restricted unpickler (:mod:`ev2hands._safe_pickle`: numpy
    arrays and plain containers only; a refused global raises ``UnsafePickleError`` naming the file and the
    global, before anything runs). ``trusted=True`` uses the standard unpickler: it runs any code the file
    holds, so only pass it for files you made yourself."""
    path = Path(path)
    if not trusted:
        return restricted_load(path)
    data = path.read_bytes()
    if not data:
        raise ValueError(f"{path}: empty file (0 bytes)")
    try:
        return pickle.loads(data)
    except Exception as err:  # corrupt pickles raise many different types
        raise ValueError(f"{path}: cannot unpickle the file ({type(err).__name__}: {err})") from err


@dataclass(frozen=True, eq=False)
class Ev2HandsRRecording:
    """One Ev2Hands-R recording.

    Attributes:
        stream: events (undistorted when read with ``undistort=True``).
        frame_index: (N,) int64 mocap frame of each event of ``stream``.
        joints: (F, 2, 21, 3) float64 metres, camera frame, [left, right].
        camera_matrix: (3, 3) intrinsics K; ``dist``: OpenCV distortion coefficients.
        frame_times_us: (F,) int64 estimated timestamp of each mocap frame: a least-squares line through the
            first event time of every frame index that has events (constant frame rate assumed).
        num_dropped: events dropped because undistortion moved them outside the sensor.
        undistorted: whether ``stream`` coordinates were undistorted.
    """

    stream: EventStream
    frame_index: np.ndarray
    joints: np.ndarray
    camera_matrix: np.ndarray
    dist: np.ndarray
    frame_times_us: np.ndarray
    num_dropped: int
    undistorted: bool
    source: str

    @property
    def num_frames(self) -> int:
        return int(self.joints.shape[0])


def _require(mapping: Any, key: str, source: str, where: str = "") -> Any:
    if not isinstance(mapping, dict):
        raise ValueError(f"{source}: expected a dict{where}, got {type(mapping).__name__}")
    if key not in mapping:
        raise ValueError(f"{source}: missing key '{key}'{where}; found keys {sorted(map(str, mapping))}")
    return mapping[key]


def _size(data: dict, camera: dict, width: int | None, height: int | None) -> tuple[int, int]:
    for src in (data, camera):
        if width is None and "width" in src:
            width = int(src["width"])
        if height is None and "height" in src:
            height = int(src["height"])
    return width or DEFAULT_WIDTH, height or DEFAULT_HEIGHT


def _numeric_array(value: Any, source: str, field: str) -> np.ndarray:
    """``value`` as an array, refusing anything but arrays and plain lists/tuples of numbers. What the
    conversion can expand to is already bounded by the restricted unpickler (shared references counted
    as often as they are reachable), so this never allocates more than the file can describe."""
    if not isinstance(value, np.ndarray | list | tuple):
        raise ValueError(f"{source}: field '{field}' must be a numeric array, got {type(value).__name__}")
    try:
        arr = np.asarray(value)
    except (ValueError, TypeError) as err:
        raise ValueError(f"{source}: field '{field}' is not a rectangular numeric array ({err})") from err
    if arr.dtype.kind not in "iufb":
        raise ValueError(f"{source}: field '{field}' must be numeric, got dtype {arr.dtype}")
    return arr


def _events_from_dict(
    data: Any, source: str, width: int | None, height: int | None, out_of_bounds: str, sort: bool
) -> tuple[EventStream, np.ndarray, dict]:
    events = _numeric_array(_require(data, "events", source), source, "events")
    camera = _require(data, "camera", source)
    if events.ndim != 2 or events.shape[1] != 5:
        raise ValueError(
            f"{source}: field 'events' must be an (N, 5) array x, y, t, p, frame_index, "
            f"got shape {events.shape}"
        )
    if events.dtype.kind not in "iuf":
        raise ValueError(f"{source}: field 'events' must be numeric, got dtype {events.dtype}")
    w, h = _size(data, camera if isinstance(camera, dict) else {}, width, height)
    if events.dtype.kind == "f":
        names = ("x", "y", "t", "p", "frame_index")
        bad = [f"{i} ({name})" for i, name in enumerate(names) if not np.all(np.isfinite(events[:, i]))]
        if bad:
            raise ValueError(
                f"{source}: field 'events' column(s) {', '.join(bad)} hold NaN or infinite values"
            )
        events = np.rint(events)
    x = check_coordinates(events[:, 0], source, "events[:, 0] (x)")
    y = check_coordinates(events[:, 1], source, "events[:, 1] (y)")
    t = convert_time(events[:, 2], "us", source, "events[:, 2] (t)")
    p = np.where(events[:, 3] == 1, 1, -1).astype(np.int8)
    stream, index = finalize_events(
        x, y, t, p, w, h, source=source, out_of_bounds=out_of_bounds, sort=sort, return_index=True
    )
    frame_index = check_coordinates(events[index, 4], source, "events[:, 4] (frame_index)")
    return stream, frame_index, camera


def read_ev2hands_r_events(
    path: str | os.PathLike[str],
    *,
    undistort: bool = False,
    width: int | None = None,
    height: int | None = None,
    out_of_bounds: str = "drop",
    sort: bool = True,
    trusted: bool = False,
) -> EventStream:
    """The events of an Ev2Hands-R pickle as stored (raw sensor coordinates unless ``undistort=True``)."""
    if undistort:
        return read_ev2hands_r(
            path, undistort=True, width=width, height=height, out_of_bounds=out_of_bounds, sort=sort,
            trusted=trusted,
        ).stream  # fmt: skip
    source = str(path)
    stream, _, _ = _events_from_dict(load_pickle(path, trusted), source, width, height, out_of_bounds, sort)
    return stream


def _frame_times(t: np.ndarray, frame_index: np.ndarray, num_frames: int) -> np.ndarray:
    valid = (frame_index >= 0) & (frame_index < num_frames)
    if not np.any(valid) or num_frames == 0:
        return np.zeros(num_frames, np.int64)
    frames = frame_index[valid]
    first_t = np.full(num_frames, np.iinfo(np.int64).max)
    np.minimum.at(first_t, frames, t[valid])
    has = first_t != np.iinfo(np.int64).max
    f = np.flatnonzero(has)
    if len(f) < 2:
        return np.full(num_frames, int(first_t[f[0]]), np.int64)
    slope, intercept = np.polyfit(f.astype(np.float64), first_t[f].astype(np.float64), 1)
    return np.rint(intercept + slope * np.arange(num_frames)).astype(np.int64)


def read_ev2hands_r(
    path: str | os.PathLike[str],
    *,
    undistort: bool = True,
    width: int | None = None,
    height: int | None = None,
    out_of_bounds: str = "drop",
    sort: bool = True,
    trusted: bool = False,
) -> Ev2HandsRRecording:
    """Read an Ev2Hands-R pickle with its ground truth; events undistorted by default.

    Raises ``ValueError`` naming the file and the key when a key is missing or has the wrong shape.
    """
    source = str(path)
    data = load_pickle(path, trusted)
    stream, frame_index, camera = _events_from_dict(data, source, width, height, out_of_bounds, sort)
    joints_mm = _numeric_array(_require(data, "joints", source), source, "joints")
    if joints_mm.ndim != 4 or joints_mm.shape[1:] != (2, 21, 3):
        raise ValueError(
            f"{source}: field 'joints' must have shape (F, 2, 21, 3) in mm, got {joints_mm.shape}"
        )
    joints_mm = joints_mm.astype(np.float64)
    K = np.asarray(_require(camera, "camera_matrix", source, " in 'camera'"), dtype=np.float64)
    if K.shape != (3, 3):
        raise ValueError(f"{source}: field 'camera.camera_matrix' must be 3x3, got shape {K.shape}")
    dist = np.asarray(_require(camera, "dist", source, " in 'camera'"), dtype=np.float64).reshape(-1)
    if len(dist) not in (4, 5, 8, 12):
        raise ValueError(
            f"{source}: field 'camera.dist' must have 4, 5, 8 or 12 coefficients, got {len(dist)}"
        )
    out_of_range = int(np.count_nonzero((frame_index < 0) | (frame_index >= len(joints_mm))))
    if out_of_range:
        warn(
            f"{source}: {out_of_range} event(s) have a frame_index outside [0, {len(joints_mm)}) "
            "(no GT frame)"
        )
    frame_times_us = _frame_times(stream.t, frame_index, len(joints_mm))
    dropped = 0
    if undistort:
        stream, kept = undistort_events(stream, K, dist)
        frame_index = frame_index[kept]
        dropped = int(np.count_nonzero(~kept))
        if dropped:
            warn(f"{source}: undistortion moved {dropped} event(s) outside the sensor; they were dropped")
    return Ev2HandsRRecording(
        stream=stream,
        frame_index=frame_index,
        joints=joints_mm / 1000.0,
        camera_matrix=K,
        dist=dist,
        frame_times_us=frame_times_us,
        num_dropped=dropped,
        undistorted=undistort,
        source=source,
    )
