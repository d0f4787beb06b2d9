"""Run-folder writers that survive a kill: the CSV logger that keeps its history across a resume, and the
checkpoint IO that writes checkpoints atomically inside the run folder.

* :class:`HistoryCSVLogger` (``logger=csv``): Lightning's ``CSVLogger`` deletes an existing
  ``metrics.csv`` when a run starts in the same folder — a run resumed from ``last.ckpt`` after a kill lost
  every step before the resume. This one keeps the file: rows before the first step the new run logs stay,
  rows at or after it (logged by the killed run after its last checkpoint, and replayed now) move to
  ``metrics.replaced.csv`` beside it, and the new rows follow. A line cut by the kill is dropped.
* :class:`AtomicCheckpointIO` (``trainer.plugins``): Lightning's default writes a checkpoint to a temporary
  file in the *system* temp folder and moves it into place, so a kill left a file of the checkpoint's size
  in ``/tmp`` for good, and the move across file systems was a copy (a kill mid-copy, half a
  ``last.ckpt``). This one writes ``.<name>.<pid>-<rand>.tmp.ckpt`` next to the target, renames it, and
  removes the temporaries of dead processes in that folder (``ev2hands._atomic``).
* :class:`RunCheckpoint` (``callbacks``: ``model_checkpoint`` and ``last_checkpoint``): Lightning's
  ``ModelCheckpoint`` that saves nothing once the run stopped on a non-finite loss, so the ``last.ckpt`` the
  stop wrote (the last good weights, at the step before the bad one) is not overwritten at the epoch end.
"""

from __future__ import annotations

import csv
import io
import logging
import math
import os
from pathlib import Path
from typing import Any

from lightning.fabric.loggers.logger import rank_zero_experiment
from lightning.fabric.plugins.io.torch_io import TorchCheckpointIO
from lightning.pytorch.callbacks import ModelCheckpoint
from lightning.pytorch.loggers import CSVLogger
from lightning.pytorch.loggers.csv_logs import ExperimentWriter

from ev2hands._atomic import atomic_write, atomic_write_text, remove_stale_temporaries

__all__ = ["REPLACED_NAME", "AtomicCheckpointIO", "HistoryCSVLogger", "RunCheckpoint"]

log = logging.getLogger("ev2hands")

#: Rows of an earlier run that a resumed (or restarted) run replaced, beside ``metrics.csv``.
REPLACED_NAME = "metrics.replaced.csv"


def _step(row: dict[str, Any]) -> float:
    try:
        return float(row.get("step") or "nan")
    except (TypeError, ValueError):
        return math.nan


def _read_rows(path: Path) -> tuple[list[str], list[dict[str, str]], bool]:
    """``(header, rows, cut)`` of a CSV file; ``cut``: its last line had no newline (dropped)."""
    with open(path, newline="") as fh:
        text = fh.read()
    cut = bool(text) and not text.endswith("\n")
    if cut:
        text = text[: text.rfind("\n") + 1]
    reader = csv.DictReader(io.StringIO(text, newline=""))
    rows = list(reader)
    return list(reader.fieldnames or []), rows, cut


def _csv_text(keys: list[str], rows: list[dict[str, Any]]) -> str:
    buffer = io.StringIO(newline="")
    writer = csv.DictWriter(buffer, fieldnames=keys, extrasaction="ignore")  # a garbled row's overflow
    writer.writeheader()
    writer.writerows(rows)
    return buffer.getvalue()


class _HistoryWriter(ExperimentWriter):
    """Lightning's experiment writer, keeping an existing ``metrics.csv`` (see the module docstring)."""

    def __init__(self, log_dir: str) -> None:
        self._history: list[dict[str, str]] | None = None
        super().__init__(log_dir=log_dir)

    def _check_log_dir_exists(self) -> None:  # Lightning's deletes metrics.csv here
        path = Path(self.metrics_file_path)
        if not path.is_file():
            return
        header, rows, cut = _read_rows(path)
        if cut:
            log.warning("%s: the last line was cut (a killed run?) and is dropped", path)
        self._history = rows
        self.metrics_keys = sorted(header)

    def save(self) -> None:
        if not self.metrics:
            return
        new_keys = self._record_new_keys()
        path = Path(self.metrics_file_path)
        if self._history is not None:
            self._merge_history(path)
        elif new_keys and path.is_file():  # new columns: rewrite the whole file, atomically
            _, rows, _ = _read_rows(path)
            atomic_write_text(path, _csv_text(self.metrics_keys, rows + self.metrics))
        elif not path.is_file():
            atomic_write_text(path, _csv_text(self.metrics_keys, self.metrics))
        else:
            with open(path, "a", newline="") as fh:
                writer = csv.DictWriter(fh, fieldnames=self.metrics_keys, extrasaction="ignore")
                writer.writerows(self.metrics)
        self.metrics = []

    def _merge_history(self, path: Path) -> None:
        """First save over an earlier run's file: keep its rows before our first step, move the rest."""
        assert self._history is not None
        first = min(_step(m) for m in self.metrics)
        kept = [r for r in self._history if not _step(r) >= first]
        replaced = [r for r in self._history if _step(r) >= first]
        self._history = None
        if replaced:
            side = path.with_name(REPLACED_NAME)
            header, earlier, _ = _read_rows(side) if side.is_file() else ([], [], False)
            keys = sorted(set(header) | set().union(*replaced))
            atomic_write_text(side, _csv_text(keys, earlier + replaced))
            log.info("%s: %d rows from step %g on were replaced by this run; kept in %s",
                     path, len(replaced), first, side)  # fmt: skip
        atomic_write_text(path, _csv_text(self.metrics_keys, kept + self.metrics))


class HistoryCSVLogger(CSVLogger):
    """``lightning.pytorch.loggers.CSVLogger`` that never deletes an earlier ``metrics.csv`` in its folder
    (module docstring); same arguments."""

    @property
    @rank_zero_experiment
    def experiment(self) -> _HistoryWriter:
        if self._experiment is not None:
            return self._experiment
        self._fs.makedirs(self.root_dir, exist_ok=True)
        self._experiment = _HistoryWriter(log_dir=self.log_dir)
        return self._experiment


class AtomicCheckpointIO(TorchCheckpointIO):
    """``torch.save`` into a temporary file beside the checkpoint, then one rename (module docstring)."""

    def save_checkpoint(
        self, checkpoint: dict[str, Any], path: str | os.PathLike[str], storage_options: Any | None = None
    ) -> None:
        import torch

        if "://" in str(path):  # remote storage (fsspec): Lightning's own transaction
            super().save_checkpoint(checkpoint, path, storage_options)
            return
        if storage_options is not None:
            raise TypeError(f"{type(self).__name__}.save_checkpoint takes no storage_options")
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        remove_stale_temporaries(path.parent)

        def write(tmp: Path) -> None:
            with open(tmp, "wb") as fh:
                torch.save(checkpoint, fh)
                fh.flush()
                os.fsync(fh.fileno())

        atomic_write(path, write)


class RunCheckpoint(ModelCheckpoint):
    """``ModelCheckpoint`` that skips every save after the module stopped on a non-finite loss
    (``Ev2HandsModule.nonfinite`` set: its ``last.ckpt`` holds the last good weights)."""

    def _should_skip_saving_checkpoint(self, trainer: Any) -> bool:
        stopped = getattr(getattr(trainer, "lightning_module", None), "nonfinite", None) is not None
        return stopped or super()._should_skip_saving_checkpoint(trainer)
