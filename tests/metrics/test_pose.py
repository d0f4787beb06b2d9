"""PCK / AUC, MPJPE, MRRPE and per-action metrics on hand-computed cases."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from ev2hands.metrics import (
    auc_from_curve,
    mpjpe_mm,
    mrrpe_mm,
    pck_auc,
    pck_curve,
    per_action_metrics,
    pose_metrics,
)

PERFECT_100 = 99.5 / 101  # PCK(0) = 0 (strict <), 1 from 1 mm on; trapezoid / 101 thresholds
PERFECT_50 = 49.5 / 51


def two_hands(num: int = 6, seed: int = 0, separation: float = 0.2) -> np.ndarray:
    """(N,2,21,3) metres: random hands about 0.5 m in front of the camera, `separation` apart in x."""
    rng = np.random.default_rng(seed)
    right = rng.normal(0.0, 0.03, size=(num, 21, 3)) + np.array([0.05, 0.0, 0.5])
    left = right + np.array([-separation, 0.0, 0.0])
    left = left + rng.normal(0.0, 0.01, size=left.shape)  # not an exact copy of the right hand
    return np.stack([left, right], axis=1)


@pytest.mark.parametrize("mode", ["relative", "right_relative", "absolute"])
def test_perfect_prediction(mode: str) -> None:
    gt = two_hands()
    curve = pck_curve(gt, gt, mode)
    assert curve.shape == (101,)
    assert curve[0] == 0.0 and np.all(curve[1:] == 1.0)
    assert pck_auc(gt, gt, mode) == pytest.approx(PERFECT_100)
    assert pck_auc(gt, gt, mode, max_mm=50) == pytest.approx(PERFECT_50)
    assert pck_curve(gt, gt, mode, max_mm=50).shape == (51,)
    assert pck_auc(gt, gt, mode, normalize="unit") == pytest.approx(1 - 0.5 / 100)
    assert mpjpe_mm(gt, gt) == 0.0
    assert mrrpe_mm(gt, gt) == 0.0


def test_constant_offset_steps_exactly_at_the_offset() -> None:
    gt = two_hands().astype(np.float32)  # float32 round-off must not decide the tie at 20 mm
    pred = gt.copy()
    pred[..., 0] += 0.02  # 20 mm along x, every joint of both hands
    absolute = pck_curve(pred, gt, "absolute")
    assert np.all(absolute[:21] == 0.0)  # strict <: an error of exactly 20 mm fails at 20 mm
    assert np.all(absolute[21:] == 1.0)
    assert pck_auc(pred, gt, "absolute") == pytest.approx(79.5 / 101)
    # Translation-invariant modes do not see a common offset.
    assert pck_auc(pred, gt, "relative") == pytest.approx(PERFECT_100)
    assert pck_auc(pred, gt, "right_relative") == pytest.approx(PERFECT_100)
    assert mpjpe_mm(pred, gt) == pytest.approx(0.0, abs=1e-3)
    assert mrrpe_mm(pred, gt) == pytest.approx(0.0, abs=1e-3)


def test_offset_of_the_left_hand_only() -> None:
    gt = two_hands()
    pred = gt.copy()
    pred[:, 0, :, 2] += 0.030  # left hand 30 mm further away
    rr = pck_curve(pred, gt, "right_relative")
    assert rr[0] == 0.0 and np.all(rr[1:31] == 0.5) and np.all(rr[31:] == 1.0)
    assert pck_auc(pred, gt, "right_relative") == pytest.approx((0.25 + 29 * 0.5 + 0.75 + 69) / 101)
    assert pck_auc(pred, gt, "relative") == pytest.approx(PERFECT_100)
    assert mrrpe_mm(pred, gt) == pytest.approx(30.0)


def test_swapped_hands() -> None:
    rng = np.random.default_rng(3)
    right = rng.normal(0.0, 0.03, size=(4, 21, 3)) + np.array([0.1, 0.0, 0.5])
    gt = np.stack([right - np.array([0.2, 0.0, 0.0]), right], axis=1)  # same hand shape, 200 mm apart
    pred = gt[:, ::-1].copy()
    # Each hand's own shape is right, so R-PCK cannot see the swap ...
    assert pck_auc(pred, gt, "relative") == pytest.approx(PERFECT_100)
    # ... RR-PCK can: the right hand's shape is right, the left hand is 400 mm off.
    rr = pck_curve(pred, gt, "right_relative")
    assert np.all(rr[1:] == 0.5)
    assert pck_auc(pred, gt, "right_relative") == pytest.approx((0.25 + 99 * 0.5) / 101)
    assert pck_auc(pred, gt, "absolute") == 0.0
    assert mrrpe_mm(pred, gt) == pytest.approx(400.0)


def test_missing_hand_masked_versus_counted() -> None:
    gt = two_hands(4)
    pred = gt.copy()
    pred[:, 0] += 1.0  # the left hand is 1 m off (e.g. a hand that is not there)
    present = np.array([[False, True]] * 4)
    assert pck_auc(pred, gt, "absolute", present=present) == pytest.approx(PERFECT_100)
    counted = pck_curve(pred, gt, "absolute")
    assert np.all(counted[1:] == 0.5)
    # NaN in a missing hand is fine when it is masked, an error when it is counted.
    gt_nan = gt.copy()
    gt_nan[:, 0] = np.nan
    assert pck_auc(pred, gt_nan, "relative", present=present) == pytest.approx(PERFECT_100)
    assert mpjpe_mm(pred, gt_nan, present=present) == 0.0
    with pytest.raises(ValueError, match="present=False"):
        pck_curve(pred, gt_nan, "relative")


def test_right_relative_needs_the_right_hand() -> None:
    gt = two_hands(2)
    pred = gt.copy()
    pred[0] += 0.5  # frame 0 is bad, but its right hand is missing: RR cannot evaluate frame 0 at all
    present = np.array([[True, False], [True, True]])
    assert pck_auc(pred, gt, "right_relative", present=present) == pytest.approx(PERFECT_100)
    assert pck_curve(pred, gt, "absolute", present=present)[100] == pytest.approx(
        2 / 3
    )  # absolute sees frame 0
    nothing = np.array([[True, False], [True, False]])
    assert np.all(np.isnan(pck_curve(pred, gt, "right_relative", present=nothing)))
    assert math.isnan(pck_auc(pred, gt, "right_relative", present=nothing))
    assert math.isnan(mrrpe_mm(pred, gt, present=nothing))


def test_pooled_pck_equals_the_official_per_frame_mean() -> None:
    gt = two_hands(7, seed=1)
    pred = gt + np.random.default_rng(2).normal(0, 0.02, size=gt.shape)
    errors = np.linalg.norm((pred - pred[:, :, :1]) - (gt - gt[:, :, :1]), axis=-1) * 1000  # (N,2,21)
    per_frame = np.stack([(errors.reshape(7, 42) < s).mean(1) for s in range(101)], axis=1)
    np.testing.assert_allclose(pck_curve(pred, gt, "relative"), per_frame.mean(0), atol=1e-12)
    curve = per_frame.mean(0)
    assert auc_from_curve(curve) == pytest.approx(np.trapezoid(curve, np.arange(101)) / 101)
    assert pck_auc(pred, gt, "relative") == pytest.approx(np.trapezoid(curve, np.arange(101)) / 101)


def test_mpjpe_is_root_relative_with_the_wrist_in_the_mean() -> None:
    gt = two_hands(3)
    pred = gt.copy()
    pred[:, :, 1:, 1] += 0.010  # every joint but the wrists 10 mm off
    assert mpjpe_mm(pred, gt) == pytest.approx(10.0 * 20 / 21)
    assert mpjpe_mm(pred, gt, mode="absolute") == pytest.approx(10.0 * 20 / 21)


def test_torch_and_numpy_inputs_agree() -> None:
    gt = two_hands(5)
    pred = gt + np.random.default_rng(4).normal(0, 0.015, size=gt.shape)
    present = np.array([[True, True], [False, True], [True, False], [True, True], [True, True]])
    for mode in ("relative", "right_relative", "absolute"):
        expected = pck_curve(pred, gt, mode, present=present)
        got = pck_curve(torch.tensor(pred), torch.tensor(gt), mode, present=torch.tensor(present))
        np.testing.assert_array_equal(expected, got)
        assert pck_auc(
            torch.tensor(pred), torch.tensor(gt), mode, 50, torch.tensor(present)
        ) == pytest.approx(pck_auc(pred, gt, mode, 50, present))


def test_pose_metrics_and_per_action() -> None:
    gt = two_hands(6)
    pred = gt.copy()
    pred[3:, :, 1:, 0] += 0.012  # the last three frames (action "clap") are off by 12 mm
    action = np.array(["wave"] * 3 + ["clap"] * 3)
    values = pose_metrics(pred, gt)
    assert set(values) == {
        "r_auc",
        "rr_auc",
        "abs_auc",
        "r_auc_50",
        "rr_auc_50",
        "abs_auc_50",
        "mpjpe_mm",
        "mrrpe_mm",
    }
    assert values["r_auc"] == pytest.approx(pck_auc(pred, gt, "relative"))
    assert values["rr_auc_50"] == pytest.approx(pck_auc(pred, gt, "right_relative", max_mm=50))
    groups = per_action_metrics(pred, gt, action)
    assert sorted(groups) == ["clap", "wave"]
    assert groups["wave"]["r_auc"] == pytest.approx(PERFECT_100)
    assert groups["wave"]["frames"] == 3
    assert groups["clap"]["mpjpe_mm"] == pytest.approx(12.0 * 20 / 21)
    assert groups["clap"]["r_auc"] == pytest.approx(pck_auc(pred[3:], gt[3:], "relative"))


def test_bad_input_messages() -> None:
    gt = two_hands(2)
    with pytest.raises(ValueError, match="mode"):
        pck_curve(gt, gt, "wrist")
    with pytest.raises(ValueError, match=r"\(N, 2, 21, 3\)"):
        pck_curve(gt[:, 0], gt[:, 0], "relative")
    with pytest.raises(ValueError, match="present"):
        pck_curve(gt, gt, "relative", present=np.ones((2, 3), bool))
    with pytest.raises(ValueError, match="max_mm"):
        pck_curve(gt, gt, "relative", max_mm=0.5)
    with pytest.raises(ValueError, match="normalize"):
        pck_auc(gt, gt, "relative", normalize="sklearn")
