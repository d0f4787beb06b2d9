"""Tracker outputs, all written atomically (temporary name in the target folder, then one rename):
``predictions.npz``, an optional CSV/Parquet table, meshes (PLY/OBJ per frame or one GLB) — see
``docs/tracking.md`` for the layouts. On any error (or Ctrl-C) the temporary file or folder is removed, so a
target path either holds a complete file or nothing new.

A run's files form one set: :func:`begin_output_set` removes the folder's completion record
``completion.json`` before the first file is written and :func:`finish_output_set` writes a new one (run id,
every file with its size and sha256) after the last, so a folder a run was killed in has no record and
:func:`load_predictions` refuses it instead of returning a mix of two runs (:func:`check_output_set`).
"""

from __future__ import annotations

import datetime
import hashlib
import json
import os
import secrets
import shutil
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

from ev2hands._atomic import atomic_dir, atomic_write, remove_stale_temporaries

from .tracker import TrackBatch

__all__ = [
    "COMPLETION_RECORD",
    "GAP_KEYS",
    "NPZ_KEYS",
    "PredictionAccumulator",
    "atomic_dir",
    "atomic_file",
    "begin_output_set",
    "check_output_set",
    "expand_gaps",
    "finish_output_set",
    "load_predictions",
    "table_columns",
    "write_meshes",
    "write_predictions_npz",
    "write_predictions_table",
]

#: Arrays of ``predictions.npz`` (plus ``meta``, a JSON string).
NPZ_KEYS = (
    "t_us", "global_orient", "hand_pose", "betas", "transl", "joints", "joints_2d",
    "present", "valid", "num_events", "presence_prob",
)  # fmt: skip
#: Run-length no-data spans of ``predictions.npz`` (``G`` spans, steps not stored as rows): first step time
#: ``gap_t_us`` (µs), ``gap_steps`` steps every ``meta["stride_us"]``, ``gap_num_events`` events per window.
GAP_KEYS = ("gap_t_us", "gap_steps", "gap_num_events")
HANDS = ("left", "right")
#: The completion record of an output folder (written last by a run, see the module docstring).
COMPLETION_RECORD = "completion.json"
#: Names a tracking run may write in its output folder (besides the video, named by the caller); only these
#: (and ``.gif``/``.mp4`` files) of a previous set are ever removed.
OUTPUT_NAMES = ("predictions.npz", "predictions.csv", "predictions.parquet", "meshes", "meshes.glb",
                "summary.json")  # fmt: skip


def atomic_file(path: str | os.PathLike[str], write: Callable[[Path], None]) -> Path:
    """Call ``write(tmp)`` on a unique temporary file next to ``path``, then rename it to ``path``
    (``ev2hands._atomic.atomic_write``: umask permissions)."""
    atomic_write(path, write)
    return Path(path)


class PredictionAccumulator:
    """Collects :class:`TrackBatch` es; :meth:`arrays` concatenates them into the ``predictions.npz`` arrays.

    Memory: about 1.4 KB per stored step (≈ 5 GB per hour of recording with data at 1 kHz); a no-data span
    (``batch.gap``) is one record of :data:`GAP_KEYS`, whatever its length. ``index`` holds each row's
    window index (not written to the npz).
    """

    def __init__(self) -> None:
        self.parts: dict[str, list[np.ndarray]] = {k: [] for k in (*NPZ_KEYS, "index")}
        self.gaps: list[tuple[int, int, int]] = []
        self.num_steps = 0  # steps covered, rows and spans

    def add(self, batch: TrackBatch) -> None:
        for key in (*NPZ_KEYS, "index"):
            self.parts[key].append(getattr(batch, key))
        self.num_steps += len(batch)
        if batch.gap is not None:
            self.gaps.append((batch.gap.t_first_us, batch.gap.num_steps, batch.gap.num_events))
            self.num_steps += batch.gap.num_steps

    @property
    def num_rows(self) -> int:
        """Steps stored as rows."""
        return sum(len(p) for p in self.parts["t_us"])

    def index(self) -> np.ndarray:
        """Window index ``(T,)`` int64 of each row."""
        parts = self.parts["index"]
        return np.concatenate(parts).astype(np.int64) if parts else np.zeros(0, np.int64)

    def arrays(self, num_pca: int = 6) -> dict[str, np.ndarray]:
        """``t_us (T,)`` int64, ``global_orient (T,2,3)``, ``hand_pose (T,2,P)``, ``betas (T,2,10)``,
        ``transl (T,2,3)`` m, ``joints (T,2,21,3)`` m, ``joints_2d (T,2,21,2)`` px, ``present (T,2)`` bool,
        ``valid (T,)`` bool, ``num_events (T,)`` int64, ``presence_prob (T,2)`` float32."""
        empty = {
            "t_us": ((0,), np.int64), "global_orient": ((0, 2, 3), np.float32),
            "hand_pose": ((0, 2, num_pca), np.float32), "betas": ((0, 2, 10), np.float32),
            "transl": ((0, 2, 3), np.float32), "joints": ((0, 2, 21, 3), np.float32),
            "joints_2d": ((0, 2, 21, 2), np.float32), "present": ((0, 2), np.bool_),
            "valid": ((0,), np.bool_), "num_events": ((0,), np.int64), "presence_prob": ((0, 2), np.float32),
        }  # fmt: skip
        out = {}
        for key in NPZ_KEYS:
            shape, dtype = empty[key]
            out[key] = (
                np.concatenate(self.parts[key]).astype(dtype) if self.parts[key] else np.zeros(shape, dtype)
            )
        gaps = np.asarray(self.gaps, np.int64).reshape(-1, 3)
        for j, key in enumerate(GAP_KEYS):
            out[key] = gaps[:, j].copy()
        return out


def write_predictions_npz(
    path: str | os.PathLike[str], arrays: dict[str, np.ndarray], meta: dict[str, Any]
) -> Path:
    """Write ``predictions.npz`` (arrays of :data:`NPZ_KEYS`, the :data:`GAP_KEYS` spans when given, and
    ``meta`` as a JSON string) atomically."""
    missing = [k for k in NPZ_KEYS if k not in arrays]
    if missing:
        raise ValueError(f"{path}: prediction arrays missing {missing}")
    keys = [*NPZ_KEYS, *(k for k in GAP_KEYS if k in arrays)]

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as fh:
            np.savez(
                fh, meta=np.array(json.dumps(meta, default=_json_default)), **{k: arrays[k] for k in keys}
            )

    return atomic_file(path, write)


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.integer, np.floating, np.bool_)):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def load_predictions(path: str | os.PathLike[str], *, check_set: bool = True) -> dict[str, Any]:
    """Read a ``predictions.npz`` back (no pickle); ``meta`` is decoded from JSON; the no-data spans
    :data:`GAP_KEYS` are empty arrays for files without them. Raises ``ValueError`` naming the file and the
    key when an array is missing or has the wrong shape.

    ``check_set``: when the folder holds a completion record, or the file was written by a tracking run
    (``meta["run_id"]``), :func:`check_output_set` must pass: a file of a run that did not finish, or one
    beside files of another run, is refused with a message saying so.
    """
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError) as err:
        raise ValueError(f"{path}: not a readable predictions.npz ({err})") from err
    for key in NPZ_KEYS:
        if key not in data:
            raise ValueError(f"{path}: missing array {key!r}")
    T = len(data["t_us"])
    for key in NPZ_KEYS:
        if len(data[key]) != T:
            raise ValueError(f"{path}: {key!r} has {len(data[key])} rows, 't_us' has {T}")
    out: dict[str, Any] = {k: data[k] for k in NPZ_KEYS}
    G = len(data["gap_t_us"]) if "gap_t_us" in data else 0
    for key in GAP_KEYS:
        arr = np.asarray(data.get(key, np.zeros(0, np.int64)))
        if arr.shape != (G,) or arr.dtype.kind not in "iu":
            raise ValueError(f"{path}: {key!r} must be ({G},) integers, got {arr.shape} {arr.dtype}")
        out[key] = arr.astype(np.int64)
    try:
        out["meta"] = json.loads(str(data["meta"])) if "meta" in data else {}
    except ValueError as err:
        raise ValueError(f"{path}: 'meta' is not valid JSON ({err})") from err
    run_id = out["meta"].get("run_id") if isinstance(out["meta"], dict) else None
    if check_set and (run_id is not None or (path.parent / COMPLETION_RECORD).exists()):
        check_output_set(path.parent, expect={path.name: run_id})
    return out


def expand_gaps(arrays: dict[str, Any], stride_us: int | None = None) -> dict[str, np.ndarray]:
    """The stored rows with every no-data span expanded into its rows (``valid = present = False``, NaN
    poses, probability 0), in time order: one row per step. Memory grows with the time span — ask for it
    only for recordings without absurd gaps. ``stride_us`` defaults to ``arrays["meta"]["stride_us"]``."""
    G = len(arrays.get("gap_t_us", ()))
    rows = {k: np.asarray(arrays[k]) for k in NPZ_KEYS}
    if not G:
        return rows
    stride = int(stride_us if stride_us is not None else arrays["meta"]["stride_us"])
    t_gap = np.concatenate(
        [t0 + stride * np.arange(n, dtype=np.int64) for t0, n in zip(arrays["gap_t_us"], arrays["gap_steps"])]
    )
    n_gap = np.repeat(np.asarray(arrays["gap_num_events"], np.int64), np.asarray(arrays["gap_steps"]))
    fill = {"t_us": t_gap, "num_events": n_gap}
    out = {}
    order = np.argsort(np.concatenate([rows["t_us"], t_gap]), kind="stable")
    for key in NPZ_KEYS:
        arr = rows[key]
        if key in fill:
            extra = fill[key]
        elif arr.dtype == np.bool_:
            extra = np.zeros((len(t_gap), *arr.shape[1:]), bool)
        elif key == "presence_prob":
            extra = np.zeros((len(t_gap), *arr.shape[1:]), arr.dtype)
        else:
            extra = np.full((len(t_gap), *arr.shape[1:]), np.nan, arr.dtype)
        out[key] = np.concatenate([arr, extra.astype(arr.dtype)])[order]
    return out


def _sha256(path: Path, block: int = 1 << 22) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(block), b""):
            digest.update(chunk)
    return digest.hexdigest()


def _file_entries(folder: Path, name: str) -> dict[str, dict[str, Any]]:
    """``{relative path: {size, sha256}}`` of output ``name`` (a file, or every file of a folder)."""
    target = folder / name
    files = sorted(p for p in target.rglob("*") if p.is_file()) if target.is_dir() else [target]
    return {p.relative_to(folder).as_posix(): {"size": p.stat().st_size, "sha256": _sha256(p)} for p in files}


def begin_output_set(output_dir: str | os.PathLike[str]) -> tuple[str, list[str]]:
    """Start a run's output set in ``output_dir``: remove temporaries of killed runs, then the completion
    record (from now on the folder reads as incomplete). Returns ``(run_id, names the previous complete
    set listed)``."""
    output_dir = Path(output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(output_dir)
    record = output_dir / COMPLETION_RECORD
    previous: list[str] = []
    if record.exists():
        try:
            previous = list(json.loads(record.read_text()).get("outputs", []))
        except (OSError, ValueError, AttributeError):
            previous = []
        record.unlink()
    stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y%m%dT%H%M%S")
    return f"{stamp}-{os.getpid()}-{secrets.token_hex(4)}", [str(n) for n in previous]


def finish_output_set(
    output_dir: str | os.PathLike[str], run_id: str, outputs: Iterable[str], previous: Iterable[str] = ()
) -> Path:
    """Close a run's output set: remove what the previous set listed and this one did not rewrite, then
    write ``completion.json`` (``run_id``, ``outputs`` names, ``files``: size and sha256 of every file)
    last."""
    output_dir = Path(output_dir)
    names = list(dict.fromkeys(outputs))
    for old in previous:
        stale = output_dir / old
        ours = old in OUTPUT_NAMES or Path(old).suffix.lower() in (".gif", ".mp4")  # never a user's file
        if old not in names and ours and Path(old).name == old:
            if stale.is_dir() and not stale.is_symlink():
                shutil.rmtree(stale, ignore_errors=True)
            elif stale.exists() or stale.is_symlink():
                stale.unlink()
    files: dict[str, dict[str, Any]] = {}
    for name in names:
        files.update(_file_entries(output_dir, name))
    record = {"run_id": run_id, "outputs": names, "files": files}
    text = json.dumps(record, indent=1) + "\n"
    return atomic_file(output_dir / COMPLETION_RECORD, lambda tmp: tmp.write_text(text))


def check_output_set(
    output_dir: str | os.PathLike[str], expect: dict[str, str | None] | None = None
) -> dict[str, Any]:
    """Check that ``output_dir`` holds one complete output set and return its completion record.

    Raises ``ValueError`` naming the folder when the record is missing (the run that wrote the files, or a
    later one over them, did not finish), unreadable, or when a listed file is missing or differs in size
    or sha256 (files of two runs); ``expect`` maps file names to the run id each must come from.
    """
    output_dir = Path(output_dir)
    record_path = output_dir / COMPLETION_RECORD
    if not record_path.exists():
        raise ValueError(
            f"{output_dir}: incomplete output set: no {COMPLETION_RECORD}, so the tracking run that wrote "
            "these files — or a later run over the same folder — did not finish; its files may be a mix "
            "of two runs. Run predict again into this folder (or a new one)."
        )
    try:
        record = json.loads(record_path.read_text())
        run_id, files = record["run_id"], record["files"]
        if not isinstance(files, dict):
            raise TypeError("'files' is not a mapping")
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise ValueError(f"{record_path}: not a readable completion record ({err})") from err
    for name, want in (expect or {}).items():
        if name not in files:
            raise ValueError(f"{output_dir}: {name} is not part of the output set of run {run_id}")
        if want is not None and want != run_id:
            raise ValueError(
                f"{output_dir}: mix of two runs: {name} comes from run {want}, {COMPLETION_RECORD} from "
                f"run {run_id}. Run predict again into this folder (or a new one)."
            )
    for rel, entry in files.items():
        path = output_dir / rel
        if Path(rel).is_absolute() or ".." in Path(rel).parts:
            raise ValueError(f"{record_path}: entry {rel!r} lies outside {output_dir}")
        if not path.is_file():
            raise ValueError(f"{output_dir}: incomplete output set of run {run_id}: {rel} is missing")
        try:
            size, sha = int(entry["size"]), str(entry["sha256"])
        except (KeyError, TypeError, ValueError) as err:
            raise ValueError(f"{record_path}: entry {rel!r} needs size and sha256 ({err})") from err
        if path.stat().st_size != size or _sha256(path) != sha:
            raise ValueError(
                f"{output_dir}: mix of two runs: {rel} is not the file run {run_id} wrote (size or sha256 "
                f"differs from {COMPLETION_RECORD}). Run predict again into this folder (or a new one)."
            )
    return record


def table_columns(arrays: dict[str, np.ndarray]) -> tuple[list[str], np.ndarray]:
    """Flatten the per-step arrays into named columns: ``(names, values (T, C) float64)``.

    Columns: ``t_us, valid, num_events``, then per hand ``h`` (left/right): ``present_h, presence_prob_h,
    transl_h_{x,y,z}, global_orient_h_{0..2}, hand_pose_h_{i}, betas_h_{i}, joint_h_{j}_{x,y,z}`` (m),
    ``joint2d_h_{j}_{u,v}`` (px).
    """
    T = len(arrays["t_us"])
    names = ["t_us", "valid", "num_events"]
    cols = [arrays["t_us"][:, None], arrays["valid"][:, None], arrays["num_events"][:, None]]
    for h, hand in enumerate(HANDS):
        names += [f"present_{hand}", f"presence_prob_{hand}"]
        cols += [arrays["present"][:, h, None], arrays["presence_prob"][:, h, None]]
        names += [f"transl_{hand}_{a}" for a in "xyz"]
        cols.append(arrays["transl"][:, h])
        names += [f"global_orient_{hand}_{i}" for i in range(3)]
        cols.append(arrays["global_orient"][:, h])
        P = arrays["hand_pose"].shape[-1]
        names += [f"hand_pose_{hand}_{i}" for i in range(P)]
        cols.append(arrays["hand_pose"][:, h])
        names += [f"betas_{hand}_{i}" for i in range(arrays["betas"].shape[-1])]
        cols.append(arrays["betas"][:, h])
        names += [f"joint_{hand}_{j}_{a}" for j in range(21) for a in "xyz"]
        cols.append(arrays["joints"][:, h].reshape(T, -1))
        names += [f"joint2d_{hand}_{j}_{a}" for j in range(21) for a in "uv"]
        cols.append(arrays["joints_2d"][:, h].reshape(T, -1))
    values = np.concatenate([np.asarray(c, np.float64).reshape(T, -1) for c in cols], axis=1)
    return names, values


def parquet_available() -> bool:
    """Whether ``pyarrow`` (needed for Parquet) is importable."""
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        return False
    return True


def write_predictions_table(
    path: str | os.PathLike[str], arrays: dict[str, np.ndarray], format: str = "csv"
) -> Path:
    """One row per stored step (:func:`table_columns`) as CSV (NaN for no data) or Parquet (needs
    ``pyarrow``); no-data spans have no rows unless ``arrays`` were expanded (:func:`expand_gaps`)."""
    if format not in ("csv", "parquet"):
        raise ValueError(f"table format must be 'csv' or 'parquet', got {format!r}")
    if format == "parquet" and not parquet_available():
        raise ValueError(
            "table format 'parquet' needs pyarrow, which is not installed; use csv or pip install pyarrow"
        )
    names, values = table_columns(arrays)
    int_cols = {"t_us", "valid", "num_events", "present_left", "present_right"}

    def write_csv(tmp: Path) -> None:
        fmt = ["%d" if n in int_cols else "%.7g" for n in names]
        with open(tmp, "w") as fh:
            fh.write(",".join(names) + "\n")
            if len(values):
                np.savetxt(fh, values, delimiter=",", fmt=fmt)

    def write_parquet(tmp: Path) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        table = pa.table(
            {
                n: (values[:, i].astype(np.int64) if n in int_cols else values[:, i])
                for i, n in enumerate(names)
            }
        )
        pq.write_table(table, tmp)

    return atomic_file(path, write_csv if format == "csv" else write_parquet)


def hand_faces() -> np.ndarray:
    """Triangle faces ``(F,3)`` of the hand model (same for both sides)."""
    from ev2hands.hands import load_hand_model

    return load_hand_model("right").faces.cpu().numpy()


def write_meshes(
    out: str | os.PathLike[str],
    t_us: np.ndarray,
    vertices: np.ndarray,
    present: np.ndarray,
    format: str = "ply",
    faces: np.ndarray | None = None,
) -> Path:
    """Meshes of the present hands per frame: ``format="ply"|"obj"`` → folder ``out`` with one file per
    frame ``<t_us>.ply`` (both hands in one mesh, left first); ``"glb"`` → one file ``out`` holding a scene
    with a node ``t<t_us>_<hand>`` per frame and hand. ``vertices (T,2,V,3)`` m, camera frame."""
    import trimesh

    if format not in ("ply", "obj", "glb"):
        raise ValueError(f"mesh format must be ply, obj or glb, got {format!r}")
    faces = hand_faces() if faces is None else np.asarray(faces)
    V = vertices.shape[2]

    def frames() -> Iterable[tuple[int, list[tuple[str, np.ndarray]]]]:
        for i in range(len(t_us)):
            hands = [
                (HANDS[h], vertices[i, h])
                for h in range(2)
                if present[i, h] and np.all(np.isfinite(vertices[i, h]))
            ]
            yield int(t_us[i]), hands

    if format == "glb":

        def write_glb(tmp: Path) -> None:
            scene = trimesh.Scene()
            for t, hands in frames():
                for name, verts in hands:
                    scene.add_geometry(trimesh.Trimesh(verts, faces, process=False), node_name=f"t{t}_{name}")
            tmp.write_bytes(scene.export(file_type="glb"))

        return atomic_file(out, write_glb)

    def fill(tmp: Path) -> None:
        for t, hands in frames():
            if not hands:
                continue
            verts = np.concatenate([v for _, v in hands])
            tris = np.concatenate([faces + k * V for k in range(len(hands))])
            trimesh.Trimesh(verts, tris, process=False).export(tmp / f"{t:012d}.{format}")

    return atomic_dir(out, fill)
