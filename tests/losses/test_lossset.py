"""LossSet: weights, the two sets, zero-weight terms not computed, skipping, totals and gradients."""

from __future__ import annotations

import math

import pytest
import torch

from ev2hands.hands import load_hand_model
from ev2hands.losses import REAL_WEIGHTS, SYNTHETIC_WEIGHTS, TERM_NAMES, LossSet
from ev2hands.losses.terms import project_points

LEAVES = ("global_orient", "hand_pose", "betas", "transl", "presence_logit", "seg_logits")


@pytest.fixture(scope="module")
def hands():
    return load_hand_model("left"), load_hand_model("right")


def decode(hands, params: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
    """Joints (B,2,21,3) and vertices (B,2,778,3) of [left, right] MANO-style parameters (B,2,·)."""
    outs = [
        model(
            global_orient=params["global_orient"][:, h],
            hand_pose=params["hand_pose"][:, h],
            betas=params["betas"][:, h],
            transl=params["transl"][:, h],
        )
        for h, model in enumerate(hands)
    ]
    return torch.stack([o.joints for o in outs], 1), torch.stack([o.vertices for o in outs], 1)


def make_batch(hands, batch_size: int = 3, num_points: int = 32, seed: int = 0) -> dict:
    g = torch.Generator().manual_seed(seed)
    params = {
        "global_orient": torch.randn(batch_size, 2, 3, generator=g) * 0.2,
        "hand_pose": torch.randn(batch_size, 2, 6, generator=g),
        "betas": (torch.randn(batch_size, 1, 10, generator=g) * 0.5).repeat(1, 2, 1),
        "transl": torch.tensor([[-0.12, 0.0, 0.5], [0.12, 0.0, 0.5]]).repeat(batch_size, 1, 1),
    }
    joints, _ = decode(hands, params)
    K = torch.tensor([[485.0, 0.0, 173.0], [0.0, 485.0, 130.0], [0.0, 0.0, 1.0]]).repeat(batch_size, 1, 1)
    return {
        **params,
        "joints": joints.detach(),
        "joints_2d": project_points(joints.detach(), K),
        "present": torch.ones(batch_size, 2, dtype=torch.bool),
        "K": K,
        "point_labels": torch.randint(0, 4, (batch_size, num_points), generator=g),
        "has_mano": torch.ones(batch_size, dtype=torch.bool),
        "has_seg": torch.ones(batch_size, dtype=torch.bool),
    }


def make_outputs(hands, batch: dict, seed: int = 1, overlap: bool = True) -> dict:
    """A prediction near the targets, as leaf parameters decoded by the hand model (hands pushed together)."""
    g = torch.Generator().manual_seed(seed)
    leaves = {
        key: (batch[key] + 0.1 * torch.randn(batch[key].shape, generator=g)).requires_grad_()
        for key in ("global_orient", "hand_pose", "betas", "transl")
    }
    params = dict(leaves)
    if overlap:
        params["transl"] = leaves["transl"] + torch.tensor([[0.1, 0.0, 0.0], [-0.1, 0.0, 0.0]])
    joints, vertices = decode(hands, params)
    num_points = batch["point_labels"].shape[1]
    return {
        **leaves,
        "joints": joints,
        "vertices": vertices,
        "presence_logit": torch.randn(batch["present"].shape, generator=g).requires_grad_(),
        "seg_logits": torch.randn(batch["present"].shape[0], num_points, 4, generator=g).requires_grad_(),
    }


def test_default_weights_are_the_papers() -> None:
    synthetic = LossSet.synthetic()
    assert synthetic.weights == SYNTHETIC_WEIGHTS
    assert synthetic.weights["joints"] == 0.01 and synthetic.weights["mano_pose"] == 10.0
    assert synthetic.weights["seg"] == 1.0 and synthetic.weights["interhand_joints"] == 100.0
    assert synthetic.weights["intersection"] == 100.0 and synthetic.weights["regularizer"] == 1.0
    real = LossSet.real()
    assert real.weights == REAL_WEIGHTS
    assert set(real.active) == {
        "joints_rel",
        "joints_2d",
        "interhand_shape",
        "interhand_joints",
        "intersection",
        "regularizer",
        "presence",
    }
    assert LossSet(mode="real").weights == real.weights
    assert set(SYNTHETIC_WEIGHTS) == set(REAL_WEIGHTS) == set(TERM_NAMES)


def test_weight_validation() -> None:
    with pytest.raises(ValueError, match=r"unknown term.*joints_rel"):
        LossSet(weights={"joint": 1.0})
    with pytest.raises(ValueError, match=">= 0"):
        LossSet(weights={"seg": -1.0})
    with pytest.raises(ValueError, match="a number"):
        LossSet(weights={"seg": "big"})
    with pytest.raises(ValueError, match="mode"):
        LossSet(mode="finetune")


def test_no_state_in_the_state_dict() -> None:
    assert LossSet.synthetic().state_dict() == {}  # faces / class weights stay out of checkpoints


def test_total_is_the_weighted_sum_and_every_term_is_logged(hands) -> None:
    batch = make_batch(hands)
    outputs = make_outputs(hands, batch)
    losses = LossSet.synthetic(weights={"mano_pose": 3.0})
    out = losses(outputs, batch)
    assert list(out.terms) == [name for name in TERM_NAMES if SYNTHETIC_WEIGHTS[name] > 0]
    assert out.skipped == ()
    for name, value in out.terms.items():
        assert value.ndim == 0 and torch.isfinite(value), name
        assert out.weighted[name].item() == pytest.approx(value.item() * losses.weights[name], rel=1e-6)
    assert out.weighted["mano_pose"].item() == pytest.approx(3.0 * out.terms["mano_pose"].item(), rel=1e-6)
    assert out.total.item() == pytest.approx(sum(v.item() for v in out.weighted.values()), rel=1e-5)
    assert out.terms["intersection"].item() > 0  # the hands were pushed into each other
    logged = out.log_dict("train/loss")
    assert (
        logged["train/loss"] is not None
        and "train/loss/seg" in logged
        and not logged["train/loss"].requires_grad
    )


def test_zero_weight_terms_are_not_computed(hands, monkeypatch) -> None:
    batch = make_batch(hands)
    outputs = make_outputs(hands, batch)
    losses = LossSet.synthetic(weights={"intersection": 0.0, "seg": 0.0})
    called: list[str] = []
    for name, term in losses.terms.items():
        original = term.forward

        def record(*args, _name=name, _original=original):
            called.append(_name)
            if _name in ("intersection", "seg"):
                raise AssertionError(f"{_name} has weight 0 and must not be computed")
            return _original(*args)

        monkeypatch.setattr(term, "forward", record)
    out = losses(outputs, batch)
    assert "intersection" not in out.terms and "seg" not in out.terms
    assert "intersection" not in called and "seg" not in called and "joints" in called
    assert not any(name in called for name in TERM_NAMES if losses.weights[name] == 0)


def test_lnes_outputs_skip_segmentation(hands) -> None:
    batch = make_batch(hands)
    outputs = make_outputs(hands, batch)
    del outputs["seg_logits"], outputs["presence_logit"]
    out = LossSet.synthetic()(outputs, batch)
    assert out.skipped == ("seg", "presence") and "seg" not in out.terms
    del outputs["joints"]
    with pytest.raises(ValueError, match="joints"):  # a required output is an error, not a skip
        LossSet.synthetic()(outputs, batch)


def test_real_set_on_real_style_batch(hands) -> None:
    batch = make_batch(hands)
    # A real batch: no MANO targets (zeros), no segmentation labels, a camera of its own per sample.
    for key in ("global_orient", "hand_pose", "betas", "transl"):
        batch[key] = torch.zeros_like(batch[key])
    batch["has_mano"][:] = False
    batch["has_seg"][:] = False
    batch["point_labels"][:] = -100
    batch["K"] = batch["K"].clone()
    batch["K"][0, :2, :2] *= 1.5
    batch["joints_2d"] = project_points(batch["joints"], batch["K"])
    outputs = make_outputs(hands, batch, overlap=False)
    outputs["joints"] = batch["joints"].clone().requires_grad_()  # perfect joints
    out = LossSet.real()(outputs, batch)
    assert "seg" not in out.terms and "joints" not in out.terms and "mano_pose" not in out.terms
    assert out.terms["joints_2d"].item() == pytest.approx(0.0, abs=1e-3)
    assert out.terms["joints_rel"].item() == pytest.approx(0.0, abs=1e-4)
    assert torch.isfinite(out.total)
    # The synthetic set on the same batch: MANO and segmentation masks give 0, never NaN.
    synthetic = LossSet.synthetic()(outputs, batch)
    for name in ("mano_orient", "mano_pose", "mano_shape", "mano_transl", "seg", "interhand_transl"):
        assert synthetic.terms[name].item() == 0.0, name
    assert torch.isfinite(synthetic.total)


def test_mixed_batch_with_missing_hands_and_no_nan(hands) -> None:
    batch = make_batch(hands, batch_size=4)
    batch["present"][1, 0] = False
    batch["present"][2] = False
    batch["joints"][2] = 0.0
    batch["has_mano"][3] = False
    out = LossSet.synthetic()(make_outputs(hands, batch), batch)
    assert all(torch.isfinite(v) for v in out.terms.values())
    out.total.backward()
    batch["present"][:] = False
    outputs = make_outputs(hands, batch)
    out = LossSet.synthetic()(outputs, batch)
    assert {name for name, v in out.terms.items() if v.item() != 0} <= {"presence", "seg"}
    out.total.backward()
    assert torch.isfinite(outputs["hand_pose"].grad).all() and outputs["hand_pose"].grad.abs().sum() == 0


@pytest.mark.parametrize("name", TERM_NAMES)
def test_every_term_backpropagates(hands, name: str) -> None:
    batch = make_batch(hands)
    outputs = make_outputs(hands, batch)
    losses = LossSet(weights={n: float(n == name) for n in TERM_NAMES})
    out = losses(outputs, batch)
    assert list(out.terms) == [name]
    out.total.backward()
    grads = [outputs[key].grad for key in LEAVES if outputs[key].grad is not None]
    assert grads, name
    assert all(torch.isfinite(g).all() for g in grads) and sum(float(g.abs().sum()) for g in grads) > 0, name


def test_no_active_term_gives_zero() -> None:
    out = LossSet(weights={n: 0.0 for n in TERM_NAMES})({"joints": torch.zeros(1, 2, 21, 3)}, {})
    assert out.total.item() == 0.0 and out.terms == {} and not math.isnan(out.total.item())


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_cuda_matches_cpu(hands) -> None:
    batch = make_batch(hands)
    outputs = make_outputs(hands, batch)
    expected = LossSet.synthetic()(outputs, batch)
    device = torch.device("cuda")
    cuda_batch = {k: v.to(device) if isinstance(v, torch.Tensor) else v for k, v in batch.items()}
    cuda_outputs = {k: v.detach().to(device).requires_grad_() for k, v in outputs.items()}
    got = LossSet.synthetic().to(device)(cuda_outputs, cuda_batch)
    for name, value in expected.terms.items():
        assert got.terms[name].device.type == "cuda"
        assert got.terms[name].item() == pytest.approx(value.item(), rel=1e-4, abs=1e-6), name
    got.total.backward()
