"""Segmentation accuracy / mIoU on hand-computed cases."""

from __future__ import annotations

import math

import pytest
import torch

from ev2hands.metrics import confusion_matrix, segmentation_accuracy, segmentation_miou
from ev2hands.metrics.segmentation import scores_from_confusion

# labels: background, left, right, no class (not evaluated), unknown (IGNORE_INDEX)
LABELS = torch.tensor([[0, 1, 2, 3, -100]])
PRED = torch.tensor([[0, 1, 1, 0, 2]])


def test_hand_computed_case() -> None:
    conf = confusion_matrix(PRED, LABELS)
    assert conf.sum() == 3  # label 3 and -100 are not evaluated
    assert conf[0, 0] == 1 and conf[1, 1] == 1 and conf[2, 1] == 1
    assert segmentation_accuracy(PRED, LABELS) == pytest.approx(2 / 3)
    scores = scores_from_confusion(conf)
    assert scores["seg_iou_background"] == 1.0
    assert scores["seg_iou_left"] == pytest.approx(1 / 2)  # TP 1, FP 1 (a right point), FN 0
    assert scores["seg_iou_right"] == 0.0
    assert segmentation_miou(PRED, LABELS) == pytest.approx(0.5)


def test_logits_equal_labels_and_class_3_predictions_are_wrong() -> None:
    logits = torch.nn.functional.one_hot(PRED, 4).float() * 5.0
    assert segmentation_accuracy(logits, LABELS) == segmentation_accuracy(PRED, LABELS)
    # Predicting "no class" for an evaluated point is an error.
    pred = torch.tensor([[3, 1, 2, 0, 0]])
    assert segmentation_accuracy(pred, LABELS) == pytest.approx(2 / 3)


def test_mask_and_empty() -> None:
    labels = torch.cat([LABELS, torch.tensor([[1, 1, 1, 1, 1]])])
    pred = torch.cat([PRED, torch.tensor([[2, 2, 2, 2, 2]])])
    has_seg = torch.tensor([True, False])
    assert segmentation_accuracy(pred, labels, mask=has_seg) == pytest.approx(2 / 3)
    assert segmentation_accuracy(pred, labels) == pytest.approx(2 / 8)
    assert math.isnan(segmentation_accuracy(pred, labels, mask=torch.tensor([False, False])))
    assert math.isnan(segmentation_miou(pred, labels, mask=torch.tensor([False, False])))


def test_bad_input() -> None:
    with pytest.raises(ValueError, match="same points"):
        confusion_matrix(PRED[:, :3], LABELS)
    with pytest.raises(ValueError, match="4-class"):
        confusion_matrix(torch.zeros(1, 5, 3), LABELS)
