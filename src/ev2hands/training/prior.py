"""Training-split statistics: the network's output prior and the mean-pose baseline."""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

__all__ = ["TrainingPrior", "compute_prior", "mean_pose_metrics"]


@dataclass(frozen=True)
class TrainingPrior:
    """Means over the present hands of sampled training windows, per hand [left, right].

    Attributes:
        global_orient: ``(2,3)`` axis-angle of the chordal mean rotation.
        hand_pose: ``(2,P)`` PCA coefficients; ``betas`` ``(2,10)``; ``transl`` ``(2,3)`` metres.
        mean_joints: ``(2,21,3)`` metres, camera frame: the mean-pose baseline's prediction (mean
            root-relative pose at the mean position; frames without the right hand still count per hand).
        num_samples: windows averaged.
    """

    global_orient: np.ndarray
    hand_pose: np.ndarray
    betas: np.ndarray
    transl: np.ndarray
    mean_joints: np.ndarray
    num_samples: int

    def network_prior(self) -> dict[str, torch.Tensor]:
        """Keyword arguments of ``net.set_output_prior``."""
        return {
            key: torch.as_tensor(getattr(self, key), dtype=torch.float32)
            for key in ("global_orient", "hand_pose", "betas", "transl")
        }


def _mean_rotation(axis_angles: np.ndarray) -> np.ndarray:
    """Chordal L2 mean of axis-angle rotations ``(K,3)`` → ``(3,)`` (SVD projection of the mean matrix)."""
    from ev2hands.hands.rotations import axis_angle_to_matrix, matrix_to_axis_angle

    if not len(axis_angles):
        return np.zeros(3)
    mats = axis_angle_to_matrix(torch.as_tensor(axis_angles, dtype=torch.float64)).mean(dim=0)
    u, _, vt = torch.linalg.svd(mats)
    rot = u @ vt
    if torch.det(rot) < 0:
        u[:, -1] = -u[:, -1]
        rot = u @ vt
    return matrix_to_axis_angle(rot[None])[0].numpy()


def mean_pose_metrics(mean_joints: np.ndarray, gt_joints: np.ndarray, present: np.ndarray) -> dict[str, Any]:
    """Pose metrics (:func:`ev2hands.metrics.pose_metrics`) of the mean-pose baseline, which predicts
    ``mean_joints (2,21,3)`` metres for every window of ``gt_joints (N,2,21,3)``, ``present (N,2)``."""
    from ev2hands.metrics import pose_metrics

    return pose_metrics(np.broadcast_to(mean_joints, gt_joints.shape), gt_joints, present)


def compute_prior(datamodule: Any, max_samples: int = 2048, split: str = "train") -> TrainingPrior:
    """Average the targets of up to ``max_samples`` evenly spaced windows of ``split``.

    Raises ``ValueError`` when no window of the split has a hand.
    """
    stage = "fit" if split in ("train", "val") else "test"
    datamodule.setup(stage)
    dataset = getattr(datamodule, f"{split}_set")
    if dataset is None or len(dataset) == 0:
        raise ValueError(f"compute_prior: the {split} split has no windows")
    if getattr(dataset, "train", False):  # the split's own targets: training augmentation moves the GT
        dataset = copy.copy(dataset)
        dataset.train = False
    count = min(int(max_samples), len(dataset))
    indices = np.unique(np.linspace(0, len(dataset) - 1, count).round().astype(np.int64))
    keys = ("global_orient", "hand_pose", "betas", "transl", "joints")
    values: dict[str, list[np.ndarray]] = {k: [] for k in keys}
    present: list[np.ndarray] = []
    for index in indices:
        item = dataset[int(index)]
        for key in keys:
            values[key].append(np.asarray(item[key], dtype=np.float64))
        present.append(np.asarray(item["present"], dtype=bool))
    mask = np.stack(present)  # (S,2)
    if not mask.any():
        raise ValueError(f"compute_prior: no hand is present in {len(indices)} windows of the {split} split")
    stacked = {k: np.stack(v) for k, v in values.items()}

    def hand_mean(array: np.ndarray) -> np.ndarray:
        out = np.zeros(array.shape[1:], dtype=np.float64)
        for hand in range(2):
            if mask[:, hand].any():
                out[hand] = array[mask[:, hand], hand].mean(axis=0)
        return out

    orient = np.stack([_mean_rotation(stacked["global_orient"][mask[:, h], h]) for h in range(2)])
    return TrainingPrior(
        global_orient=orient,
        hand_pose=hand_mean(stacked["hand_pose"]),
        betas=hand_mean(stacked["betas"]),
        transl=hand_mean(stacked["transl"]),
        mean_joints=hand_mean(stacked["joints"]).astype(np.float32),
        num_samples=len(indices),
    )
