"""Finding and reading training run directories (single runs and Hydra multirun sweeps).

A run directory holds ``run_info.json`` and/or ``metrics.json`` (``docs/report.md`` lists every file read);
a sweep directory holds run directories ``<num>_<name>/`` (or any sub-folders holding runs) and usually a
``multirun.yaml``. Every file is untrusted: JSON and CSV only, ``.npz`` without pickle.
"""

from __future__ import annotations

import csv
import json
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["Run", "find_runs", "load_run", "read_metrics_csv", "read_test_predictions"]

_RUN_FILES = ("run_info.json", "metrics.json")


#: Largest run JSON file read (bytes); run files are a few kB.
MAX_JSON_BYTES = 16 << 20


def _read_json(path: Path) -> dict[str, Any]:
    """A JSON object file of at most :data:`MAX_JSON_BYTES`; ``ValueError`` naming the file otherwise."""
    try:
        size = path.stat().st_size
        if size > MAX_JSON_BYTES:
            raise ValueError(f"{size:,} bytes, more than the {MAX_JSON_BYTES:,} a run file may hold")
        data = json.loads(path.read_bytes())
    except RecursionError as err:
        raise ValueError(f"{path}: not readable JSON (nested too deeply to be a run file)") from err
    except (OSError, ValueError) as err:
        raise ValueError(f"{path}: not readable JSON ({err})") from err
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a JSON object, got {type(data).__name__}")
    return data


def read_metrics_csv(path: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """Columns of a Lightning CSVLogger ``metrics.csv`` as float arrays (empty cells → NaN)."""
    path = Path(path)
    try:
        with open(path, newline="") as fh:
            rows = list(csv.reader(fh))
    except OSError as err:
        raise ValueError(f"{path}: not readable ({err})") from err
    if not rows:
        return {}
    header, body = rows[0], rows[1:]
    out: dict[str, np.ndarray] = {}
    for j, name in enumerate(header):
        values = []
        for r, row in enumerate(body):
            cell = row[j].strip() if j < len(row) else ""
            try:
                values.append(float(cell) if cell else math.nan)
            except ValueError as err:
                raise ValueError(
                    f"{path}: row {r + 2}, column {name!r}: expected a number, got {cell!r}"
                ) from err
        out[name] = np.asarray(values, np.float64)
    return out


def _wandb_summary(run_dir: Path) -> dict[str, Any]:
    """Merged ``files/wandb-summary.json`` of ``wandb/offline-run-*`` (latest last), numbers only."""
    out: dict[str, Any] = {}
    for d in sorted(run_dir.glob("wandb/offline-run-*")):
        f = d / "files" / "wandb-summary.json"
        if f.is_file():
            try:
                data = _read_json(f)
            except ValueError:
                continue
            out.update(
                {k: v for k, v in data.items() if isinstance(v, (int, float)) and not isinstance(v, bool)}
            )
    return out


@dataclass
class Run:
    """One training run: its name, switches, final metrics, logged history and test predictions."""

    name: str
    path: Path
    switches: dict[str, str] = field(default_factory=dict)
    info: dict[str, Any] = field(default_factory=dict)
    metrics: dict[str, float] = field(default_factory=dict)
    history: dict[str, np.ndarray] = field(default_factory=dict)
    wandb: dict[str, Any] = field(default_factory=dict)
    number: int | None = None

    @property
    def dataset(self) -> str:
        """``"real"`` (Ev2Hands-R test, or fine-tuned on real data) or ``"synthetic"``."""
        target = str(self.info.get("data", {}).get("target", "")).lower()
        if self.switches.get("finetune", "none") not in ("none", "", None) or "real" in target:
            return "real"
        return "synthetic"

    @property
    def predictions_path(self) -> Path | None:
        p = self.path / "test_predictions.npz"
        return p if p.is_file() else None

    def predictions(self) -> dict[str, np.ndarray] | None:
        """``test_predictions.npz`` (``pred_joints``, ``gt_joints``, ``present``, ``action``, ...) or None.

        Checked before use (:func:`read_test_predictions`); ``ValueError`` naming the file and the array.
        """
        p = self.predictions_path
        return None if p is None else read_test_predictions(p)

    def metric(self, key: str) -> float:
        """A final metric (``test/r_auc``, ...) from ``metrics.json``, else the wandb summary; else NaN."""
        value = self.metrics.get(key, self.wandb.get(key))
        return math.nan if value is None else float(value)


#: Arrays of ``test_predictions.npz`` with one row per window, and their per-row shapes.
_PREDICTION_ROWS = {"pred_joints": (2, 21, 3), "gt_joints": (2, 21, 3), "present": (2,), "pred_present": (2,),
                    "presence_prob": (2,), "t_end_us": (), "action": ()}  # fmt: skip


def read_test_predictions(path: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """Read and check a ``test_predictions.npz`` (no pickle).

    Every array header's declared size is checked against the bytes the archive holds before anything is
    loaded; ``pred_joints`` and ``gt_joints`` must be real ``(N,2,21,3)`` metres, the other per-window
    arrays (:data:`_PREDICTION_ROWS`) have ``N`` rows, ``present`` is boolean and the joints of every hand
    marked present are finite. Raises ``ValueError`` naming the file and the array.
    """
    import zipfile
    import zlib

    from ev2hands.events.readers.numpy_io import check_numpy_sizes

    path = Path(path)
    check_numpy_sizes(path)  # names the file; an archive that is not a zip is refused here
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as err:
        raise ValueError(f"{path}: not a readable test_predictions.npz ({err})") from err
    for key in ("pred_joints", "gt_joints"):
        if key not in data:
            raise ValueError(f"{path}: missing array {key!r}")
        arr = data[key]
        if arr.ndim != 4 or arr.shape[1:] != (2, 21, 3) or arr.dtype.kind not in "fiu":
            raise ValueError(
                f"{path}: {key!r} must be (N,2,21,3) metres (numbers), got {arr.dtype} {arr.shape}"
            )
    n = len(data["gt_joints"])
    for key, row in _PREDICTION_ROWS.items():
        if key in data and data[key].shape != (n, *row):
            raise ValueError(
                f"{path}: {key!r} has shape {data[key].shape}: expected ({', '.join(map(str, (n, *row)))}) "
                f"(one row per window, as 'gt_joints' has {n})"
            )
    if "present" in data:
        present = data["present"]
        if present.dtype != bool and not (present.dtype.kind in "iu" and np.isin(present, (0, 1)).all()):
            raise ValueError(f"{path}: 'present' must be boolean (N,2), got {present.dtype}")
        present = present.astype(bool)
    else:
        present = np.ones((n, 2), bool)
    for key in ("pred_joints", "gt_joints"):
        bad = present & ~np.isfinite(data[key]).all(axis=(2, 3))
        if bad.any():
            window, hand = (int(i) for i in np.argwhere(bad)[0])
            raise ValueError(
                f"{path}: {key!r} holds non-finite joints of a present hand ({int(bad.sum())} hand(s), first "
                f"at window {window}, {('left', 'right')[hand]} hand): expected finite metres where "
                "'present' is true"
            )
    return data


def _mapping_field(info: dict[str, Any], key: str, path: Path) -> dict[str, Any]:
    value = info.get(key)
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise ValueError(f"{path}: field {key!r} is {type(value).__name__}: expected a JSON object")
    return value


def load_run(path: str | os.PathLike[str]) -> Run:
    """Read one run directory (see the module docstring)."""
    path = Path(path)
    if not path.is_dir():
        raise ValueError(f"{path}: not a run directory")
    info = _read_json(path / "run_info.json") if (path / "run_info.json").is_file() else {}
    for key in ("switches", "data"):
        _mapping_field(info, key, path / "run_info.json")
    metrics_raw = _read_json(path / "metrics.json") if (path / "metrics.json").is_file() else {}
    metrics = {}
    for k, v in metrics_raw.items():
        if v is None:
            metrics[k] = math.nan
        elif isinstance(v, (int, float)) and not isinstance(v, bool):
            metrics[k] = float(v)
    history: dict[str, np.ndarray] = {}
    csvs = sorted(path.glob("csv/**/metrics.csv")) or sorted(path.glob("**/metrics.csv"))
    if csvs:
        history = read_metrics_csv(csvs[-1])
    m = re.match(r"^(\d+)_(.+)$", path.name)
    name = str(info.get("name") or (m.group(2) if m else path.name))
    switches = {str(k): str(v) for k, v in (info.get("switches") or {}).items()}
    return Run(
        name=name, path=path, switches=switches, info=info, metrics=metrics, history=history,
        wandb=_wandb_summary(path), number=int(m.group(1)) if m else None,
    )  # fmt: skip


def _is_run(path: Path) -> bool:
    return any((path / f).is_file() for f in _RUN_FILES)


def find_runs(path: str | os.PathLike[str]) -> list[Run]:
    """The runs of ``path``: itself when it is a run directory, else every run below it (sorted by the
    sweep number, then the path). Raises ``ValueError`` naming the folder when there is none."""
    path = Path(path)
    if not path.is_dir():
        raise ValueError(f"{path}: no such directory")
    if _is_run(path):
        return [load_run(path)]
    dirs = sorted({p.parent for f in _RUN_FILES for p in path.glob(f"**/{f}") if "report" not in p.parts})
    runs = [load_run(d) for d in dirs]
    if not runs:
        raise ValueError(
            f"{path}: holds no run (expected run_info.json or metrics.json here or in sub-folders)"
        )
    return sorted(runs, key=lambda r: (r.number if r.number is not None else 1 << 30, str(r.path)))
