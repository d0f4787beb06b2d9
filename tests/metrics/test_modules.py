"""torchmetrics accumulators equal the plain functions, merge over batches and across (simulated) ranks."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from ev2hands.hands import collision_percentage, load_hand_model
from ev2hands.metrics import (
    HandPoseMetrics,
    SegmentationMetrics,
    coll_pct,
    confusion_matrix,
    per_action_metrics,
    pose_metrics,
)
from ev2hands.metrics.segmentation import scores_from_confusion

FIXED_KEYS = {"r_auc", "rr_auc", "abs_auc", "r_auc_50", "rr_auc_50", "abs_auc_50", "mpjpe_mm", "mrrpe_mm"}


def random_batch(num: int, seed: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    gt = torch.randn(num, 2, 21, 3, generator=g) * 0.03 + torch.tensor([0.0, 0.0, 0.5])
    gt[:, 0] -= torch.tensor([0.15, 0.0, 0.0])
    pred = gt + torch.randn(gt.shape, generator=g) * 0.02
    present = torch.rand(num, 2, generator=g) > 0.2
    return pred, gt, present


def test_hand_pose_metrics_equal_the_functions_over_batches() -> None:
    batches = [random_batch(5, s) for s in range(3)]
    metric = HandPoseMetrics(actions=["wave", "clap"])
    actions = []
    for i, (pred, gt, present) in enumerate(batches):
        names = ["wave" if (i + k) % 2 else "clap" for k in range(5)]
        actions += names
        metric.update(pred, gt, present, presence_logit=torch.where(present, 1.0, -1.0), action=names)
    values = metric.compute()
    pred = torch.cat([b[0] for b in batches])
    gt = torch.cat([b[1] for b in batches])
    present = torch.cat([b[2] for b in batches])
    expected = pose_metrics(pred, gt, present)
    assert FIXED_KEYS <= set(values)
    for key in FIXED_KEYS:
        assert float(values[key]) == pytest.approx(expected[key], rel=1e-12), key
    assert float(values["frames"]) == 15
    assert float(values["presence_acc"]) == 1.0
    groups = per_action_metrics(pred, gt, actions, present)
    assert float(values["r_auc/wave"]) == pytest.approx(groups["wave"]["r_auc"])
    assert float(values["frames/clap"]) == groups["clap"]["frames"]
    metric.reset()
    pred, gt, present = batches[0]
    metric.update(pred, gt, present, action=["wave"] * 5)
    assert float(metric.compute()["r_auc"]) == pytest.approx(pose_metrics(pred, gt, present)["r_auc"])


def test_merge_state_is_the_ddp_reduction() -> None:
    (p1, g1, m1), (p2, g2, m2) = random_batch(4, 10), random_batch(6, 11)
    rank0, rank1, full = HandPoseMetrics(), HandPoseMetrics(), HandPoseMetrics()
    rank0.update(p1, g1, m1)
    rank1.update(p2, g2, m2)
    full.update(torch.cat([p1, p2]), torch.cat([g1, g2]), torch.cat([m1, m2]))
    rank0.merge_state(rank1)
    merged, expected = rank0.compute(), full.compute()
    for key in FIXED_KEYS:
        assert float(merged[key]) == pytest.approx(float(expected[key]), rel=1e-12)


def test_unknown_action_and_bad_shapes() -> None:
    pred, gt, present = random_batch(2, 0)
    metric = HandPoseMetrics(actions=["wave"])
    with pytest.raises(ValueError, match="unknown action"):
        metric.update(pred, gt, present, action=["wave", "jump"])
    with pytest.raises(ValueError, match=r"\(B, 2, 21, 3\)"):
        HandPoseMetrics().update(pred[:, 0], gt[:, 0])


@pytest.fixture(scope="module")
def meshes() -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(4,2,778,3): overlapping, slightly overlapping, far apart, overlapping; and the faces."""
    left, right = load_hand_model("left"), load_hand_model("right")
    lv, rv = left().vertices[0], right().vertices[0]
    shifts = torch.tensor([[0.0, 0.0, 0.0], [0.2, 0.0, 0.0], [1.0, 0.0, 0.0], [0.1, 0.0, 0.0]])
    vertices = torch.stack([torch.stack([lv + s, rv]) for s in shifts])
    return vertices, left.faces, right.faces


def test_coll_pct_means_over_close_frames(meshes) -> None:
    vertices, lf, rf = meshes
    stats = collision_percentage(vertices[:, 0], vertices[:, 1], lf, rf)
    assert list(stats.close) == [True, True, False, True] and stats.pairs_percent[0] > 0
    expected = stats.pairs_percent[[0, 1, 3]].mean()
    assert coll_pct(vertices) == pytest.approx(expected)
    # A frame with a missing hand is not evaluated.
    present = torch.tensor([[True, True], [True, True], [True, True], [False, True]])
    assert coll_pct(vertices, present) == pytest.approx(stats.pairs_percent[[0, 1]].mean())
    assert coll_pct(vertices, kind="triangles") == pytest.approx(stats.triangles_percent[[0, 1, 3]].mean())
    assert math.isnan(coll_pct(vertices[2:3]))  # no close frame


def test_hand_pose_metrics_coll_pct(meshes) -> None:
    vertices, _, _ = meshes
    joints = torch.zeros(4, 2, 21, 3)
    present = torch.tensor([[True, True], [True, True], [True, True], [False, True]])
    metric = HandPoseMetrics()
    metric.update(joints[:2], joints[:2], present[:2], pred_vertices=vertices[:2])
    metric.update(joints[2:], joints[2:], present[2:], pred_vertices=vertices[2:])
    values = metric.compute()
    assert float(values["coll_pct"]) == pytest.approx(coll_pct(vertices, present))
    assert float(values["coll_frames"]) == 2
    no_meshes = HandPoseMetrics()
    no_meshes.update(joints, joints, present)
    assert "coll_pct" not in no_meshes.compute()  # no meshes given, no Coll%


def test_segmentation_metrics_merge_batches() -> None:
    g = torch.Generator().manual_seed(0)
    logits = [torch.randn(3, 50, 4, generator=g) for _ in range(2)]
    labels = [
        torch.randint(-1, 4, (3, 50), generator=g).masked_fill_(torch.rand(3, 50, generator=g) < 0.1, -100)
        for _ in range(2)
    ]
    labels = [torch.where(lab == -1, torch.full_like(lab, -100), lab) for lab in labels]
    has_seg = [torch.tensor([True, False, True]), torch.tensor([True, True, True])]
    metric = SegmentationMetrics()
    for lo, la, hs in zip(logits, labels, has_seg):
        metric.update(lo, la, hs)
    conf = confusion_matrix(torch.cat(logits), torch.cat(labels), mask=torch.cat(has_seg))
    expected = scores_from_confusion(conf)
    values = metric.compute()
    assert {"seg_acc", "seg_miou"} <= set(values)
    for key, value in expected.items():
        assert float(values[key]) == pytest.approx(value)
    assert np.isfinite(float(values["seg_miou"]))


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_cuda_metrics_match_cpu(meshes) -> None:
    vertices, _, _ = meshes
    pred, gt, present = random_batch(4, 5)
    cpu, gpu = HandPoseMetrics(), HandPoseMetrics().to("cuda")
    cpu.update(pred, gt, present, pred_vertices=vertices)
    gpu.update(pred.cuda(), gt.cuda(), present.cuda(), pred_vertices=vertices.cuda())
    expected, got = cpu.compute(), gpu.compute()
    for key, value in expected.items():
        assert float(got[key]) == pytest.approx(float(value), rel=1e-9, nan_ok=True), key
    seg_cpu, seg_gpu = SegmentationMetrics(), SegmentationMetrics().to("cuda")
    logits, labels = torch.randn(2, 30, 4), torch.randint(0, 4, (2, 30))
    seg_cpu.update(logits, labels)
    seg_gpu.update(logits.cuda(), labels.cuda())
    assert float(seg_gpu.compute()["seg_miou"]) == pytest.approx(float(seg_cpu.compute()["seg_miou"]))
