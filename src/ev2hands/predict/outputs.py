"""Tracker outputs, all written atomically (temporary name in the target folder, then one rename):
``predictions.npz``, an optional CSV/Parquet table, meshes (PLY/OBJ per frame or one GLB) — see
``docs/tracking.md`` for the layouts. On any error (or Ctrl-C) the temporary file or folder is removed, so a
target path either holds a complete file or nothing new.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

from .tracker import TrackBatch

__all__ = [
    "NPZ_KEYS",
    "PredictionAccumulator",
    "atomic_dir",
    "atomic_file",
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
HANDS = ("left", "right")


def atomic_file(path: str | os.PathLike[str], write: Callable[[Path], None]) -> Path:
    """Call ``write(tmp)`` on a unique temporary file next to ``path``, then rename it to ``path``."""
    from ev2hands.events.readers._common import atomic_write

    atomic_write(path, write)
    return Path(path)


def atomic_dir(path: str | os.PathLike[str], fill: Callable[[Path], None]) -> Path:
    """Fill a unique temporary folder next to ``path``, then replace ``path`` by it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent))
    try:
        fill(tmp)
        if path.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".old", dir=path.parent))
            os.replace(path, old / "x")
            os.replace(tmp, path)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return path


class PredictionAccumulator:
    """Collects :class:`TrackBatch` es; :meth:`arrays` concatenates them into the ``predictions.npz`` arrays.

    Memory: about 1.4 KB per 1 ms step (≈ 5 GB per hour of recording at 1 kHz).
    """

    def __init__(self) -> None:
        self.parts: dict[str, list[np.ndarray]] = {k: [] for k in NPZ_KEYS}
        self.num_steps = 0

    def add(self, batch: TrackBatch) -> None:
        for key in NPZ_KEYS:
            self.parts[key].append(getattr(batch, "t_us" if key == "t_us" else key))
        self.num_steps += len(batch)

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
        return out


def write_predictions_npz(
    path: str | os.PathLike[str], arrays: dict[str, np.ndarray], meta: dict[str, Any]
) -> Path:
    """Write ``predictions.npz`` (arrays of :data:`NPZ_KEYS` + ``meta`` JSON string) atomically."""
    missing = [k for k in NPZ_KEYS if k not in arrays]
    if missing:
        raise ValueError(f"{path}: prediction arrays missing {missing}")

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as fh:
            np.savez(
                fh, meta=np.array(json.dumps(meta, default=_json_default)), **{k: arrays[k] for k in NPZ_KEYS}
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


def load_predictions(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read a ``predictions.npz`` back (no pickle); ``meta`` is decoded from JSON. Raises ``ValueError``
    naming the file and the key when an array is missing or has the wrong shape."""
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
    out["meta"] = json.loads(str(data["meta"])) if "meta" in data else {}
    return out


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
    """One row per step (:func:`table_columns`) as CSV (NaN for no data) or Parquet (needs ``pyarrow``)."""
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
