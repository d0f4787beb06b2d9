"""Evaluation bookkeeping of a val/test epoch: predictions, targets and the fixed-name metrics."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

__all__ = ["SEG_CLASSES", "NonFinitePredictionError", "PredictionRecorder"]

#: Segmentation classes scored by ``seg_acc`` / ``seg_miou`` (background, left, right); label 3 (a mixed
#: pixel or noise, the "no class" key) and unlabelled points are not scored (ev2hands.metrics.segmentation).
SEG_CLASSES = (0, 1, 2)


class NonFinitePredictionError(ValueError):
    """The network predicted NaN/inf joints for a hand that is present: its weights are unusable."""


class PredictionRecorder:
    """Collects per-window predictions and targets over an epoch (host memory, float32).

    ``update(outputs, batch)`` per batch; ``compute(faces)`` → metrics; ``arrays()`` → the
    ``test_predictions.npz`` content (``pred_joints``, ``gt_joints`` ``(N,2,21,3)`` metres, ``present``
    ``(N,2)``, ``pred_present`` ``(N,2)``, ``presence_prob`` ``(N,2)``, ``t_end_us``, ``action``).
    """

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self._parts: dict[str, list[np.ndarray]] = {}
        self._actions: list[str] = []
        self._confusion = np.zeros((4, 4), dtype=np.int64)
        self._vertices: list[np.ndarray] = []
        self.num_samples = 0

    def _add(self, key: str, value: torch.Tensor | np.ndarray) -> None:
        array = value.detach().float().cpu().numpy() if torch.is_tensor(value) else np.asarray(value)
        self._parts.setdefault(key, []).append(array)

    def update(
        self, outputs: dict[str, torch.Tensor], batch: dict[str, Any], presence_threshold: float
    ) -> None:
        """Record one batch (``outputs`` of the network, ``batch`` of ``collate_event_batch``)."""
        size = int(outputs["joints"].shape[0])
        self._add("pred_joints", outputs["joints"])
        self._add("gt_joints", batch["joints"])
        self._add("present", batch["present"].bool())
        if "presence_logit" in outputs:
            prob = torch.sigmoid(outputs["presence_logit"].detach().float())
        else:
            prob = torch.ones(size, 2)
        self._add("presence_prob", prob)
        self._add("pred_present", prob >= presence_threshold)
        t_end = batch.get("t_end_us")
        self._add("t_end_us", t_end if torch.is_tensor(t_end) else torch.full((size,), -1, dtype=torch.int64))
        actions = batch.get("action")
        if isinstance(actions, Sequence) and not isinstance(actions, str) and len(actions) == size:
            self._actions.extend("" if a is None else str(a) for a in actions)
        else:
            self._actions.extend([""] * size)
        if "vertices" in outputs:
            self._vertices.append(outputs["vertices"].detach().float().cpu().numpy().astype(np.float32))
        if "seg_logits" in outputs and "point_labels" in batch:
            self._update_confusion(outputs["seg_logits"], batch["point_labels"], batch.get("has_seg"))
        self.num_samples += size

    def _update_confusion(self, logits: torch.Tensor, labels: torch.Tensor, has_seg: Any) -> None:
        from ev2hands.metrics.segmentation import confusion_matrix

        mask = has_seg.detach().cpu().bool() if torch.is_tensor(has_seg) else None
        self._confusion += confusion_matrix(logits.detach().cpu(), labels.detach().cpu(), mask=mask).numpy()

    def arrays(self) -> dict[str, np.ndarray]:
        """Concatenated per-window arrays (empty arrays of the right shapes when nothing was recorded)."""
        out: dict[str, np.ndarray] = {}
        empty = {
            "pred_joints": np.zeros((0, 2, 21, 3), np.float32),
            "gt_joints": np.zeros((0, 2, 21, 3), np.float32),
            "present": np.zeros((0, 2), bool),
            "pred_present": np.zeros((0, 2), bool),
            "presence_prob": np.zeros((0, 2), np.float32),
            "t_end_us": np.zeros((0,), np.int64),
        }
        for key, default in empty.items():
            parts = self._parts.get(key)
            out[key] = np.concatenate(parts).astype(default.dtype) if parts else default
        out["action"] = np.asarray(self._actions, dtype=str)
        return out

    def compute(self, faces: tuple[np.ndarray, np.ndarray] | None = None) -> dict[str, float]:
        """Fixed-name metrics: pose (``r_auc``, ``rr_auc``, ``abs_auc``, ``*_auc_50``, ``mpjpe_mm``,
        ``mrrpe_mm``), ``coll_pct`` (needs ``faces``), ``seg_acc``, ``seg_miou``, ``presence_acc``.

        Raises :class:`NonFinitePredictionError` when a present hand's predicted joints are not finite
        (instead of the metric's "mark missing hands" message, which is about ground truth)."""
        from ev2hands.metrics import pose_metrics

        data = self.arrays()
        metrics: dict[str, float] = {}
        bad = data["present"] & ~np.isfinite(data["pred_joints"]).all(axis=(2, 3))
        if bad.any():
            window, hand = (int(i) for i in np.argwhere(bad)[0])
            raise NonFinitePredictionError(
                f"the network predicted non-finite joints for {int(bad.any(1).sum())} of {len(bad)} windows "
                f"(first: window {window}, {('left', 'right')[hand]} hand): its weights are unusable "
                "(they overflow, or the run diverged)"
            )
        if len(data["pred_joints"]):
            metrics.update(pose_metrics(data["pred_joints"], data["gt_joints"], data["present"]))
            metrics["presence_acc"] = float((data["pred_present"] == data["present"]).mean())
        if faces is not None and self._vertices:
            metrics["coll_pct"] = self._collision_pct(faces, data["present"])
        if self._confusion.sum() > 0:
            from ev2hands.metrics.segmentation import scores_from_confusion

            scores = scores_from_confusion(torch.from_numpy(self._confusion))
            metrics["seg_acc"], metrics["seg_miou"] = scores["seg_acc"], scores["seg_miou"]
        return metrics

    def _collision_pct(self, faces: tuple[np.ndarray, np.ndarray], present: np.ndarray) -> float:
        """Mean Coll% of the predicted meshes over frames whose hands are both present and closer than
        50 mm (paper rule; :func:`ev2hands.metrics.coll_pct`); nan when no frame qualifies."""
        from ev2hands.metrics import coll_pct

        faces_t = tuple(torch.as_tensor(np.asarray(f), dtype=torch.int64) for f in faces)
        return coll_pct(np.concatenate(self._vertices), present, faces=faces_t)  # type: ignore[arg-type]
