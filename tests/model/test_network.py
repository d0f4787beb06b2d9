"""Ev2HandsNet / LNESNet: outputs, variants, attention, parameter count, checkpoint contents, prior and
the fused inference path against the straightforward reference."""

from __future__ import annotations

import pytest
import torch

from ev2hands.hands import load_hand_model
from ev2hands.model import Ev2HandsNet, FeatureWiseAttention, LNESNet, matrix_to_rot6d, rot6d_to_matrix
from ev2hands.model.layers import MLPHead
from ev2hands.model.reference import reference_forward
from tests.model.conftest import make_points, randomize_for_comparison

HAND_KEYS = {"global_orient", "hand_pose", "betas", "transl", "presence_logit", "joints", "vertices"}


def _check_hand_outputs(out: dict[str, torch.Tensor], batch: int, pca: int = 6) -> None:
    shapes = {
        "global_orient": (batch, 2, 3),
        "hand_pose": (batch, 2, pca),
        "betas": (batch, 2, 10),
        "transl": (batch, 2, 3),
        "presence_logit": (batch, 2),
        "joints": (batch, 2, 21, 3),
        "vertices": (batch, 2, 778, 3),
    }
    for key, shape in shapes.items():
        assert tuple(out[key].shape) == shape, key
        assert torch.isfinite(out[key]).all(), key


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(in_channels=5),
        dict(in_channels=4),
        dict(in_channels=5, attention="none"),
        dict(in_channels=5, rotation="rot6d"),
        dict(in_channels=5, num_pca_comps=10),
        dict(in_channels=5, attention="feature_wise_concat"),
    ],
    ids=["ec", "raw", "no_attention", "rot6d", "pca10", "concat"],
)
def test_forward_shapes(kwargs: dict) -> None:
    net = Ev2HandsNet(size="small", **kwargs)
    points = make_points(2, 384, kwargs["in_channels"])
    out = net(points)
    _check_hand_outputs(out, 2, kwargs.get("num_pca_comps", 6))
    assert out["seg_logits"].shape == (2, 384, 4)
    if kwargs.get("rotation") == "rot6d":
        assert out["rot6d"].shape == (2, 2, 6)
    out["joints"].sum().backward()  # differentiable end to end
    assert net.sa1.mlps[0].layers[0].linear.weight.grad is not None


def test_presence_off_and_lnes() -> None:
    out = Ev2HandsNet(size="small", presence=False).eval()(make_points(1, 256))
    assert "presence_logit" not in out and out["joints"].shape == (1, 2, 21, 3)
    net = LNESNet(size="small")
    out = net(torch.rand(2, 2, 65, 87))
    _check_hand_outputs(out, 2)
    assert "seg_logits" not in out
    with pytest.raises(ValueError, match="channels"):
        net(torch.rand(1, 3, 32, 32))


def test_lnes_paper_is_resnet18_sized() -> None:
    net = LNESNet(size="paper", rotation="rot6d")
    backbone = sum(p.numel() for n, p in net.named_parameters() if not n.startswith("heads"))
    # torchvision's resnet18 has 11,689,512 parameters: minus its 3-channel stem conv (64·3·49) and fc
    # (512·1000 + 1000), plus our 2-channel stem conv (64·2·49).
    assert backbone == 11_689_512 - 64 * 3 * 49 - 513_000 + 64 * 2 * 49
    out = net.eval()(torch.rand(1, 2, 64, 64))
    assert out["rot6d"].shape == (1, 2, 6)


def test_bad_input_messages() -> None:
    net = Ev2HandsNet(size="small")
    with pytest.raises(ValueError, match="in_channels=5"):
        net(make_points(1, 256, 4))
    with pytest.raises(ValueError, match="at least 128"):
        net(make_points(1, 100))
    with pytest.raises(ValueError, match=r"\(B, N, 5\)"):
        net(torch.zeros(256, 5))
    with pytest.raises(ValueError, match="attention"):
        Ev2HandsNet(attention="cross")
    with pytest.raises(ValueError, match="size"):
        Ev2HandsNet(size="huge")


def test_inference_is_deterministic() -> None:
    net = Ev2HandsNet(size="small").eval()
    points = make_points(2, 512, seed=3)
    with torch.no_grad():
        a, b = net(points), net(points)
    assert all(torch.equal(a[k], b[k]) for k in a)
    # One sample alone gives the same result as inside a batch.
    with torch.no_grad():
        single = net(points[1:])
    torch.testing.assert_close(single["joints"][0], a["joints"][1], atol=1e-5, rtol=1e-4)


def test_attention_shapes_and_softmax_axis() -> None:
    torch.manual_seed(0)
    query, keys, values = torch.randn(3, 50, 16), torch.randn(3, 50, 4), torch.randn(3, 50, 16)
    hand, attn = FeatureWiseAttention()(query, keys, values)
    assert hand.shape == (3, 50, 4) and attn.shape == (3, 4, 16)
    torch.testing.assert_close(attn.sum(dim=1), torch.ones(3, 16))  # softmax over the class axis
    assert not torch.allclose(attn.sum(dim=2), torch.ones(3, 4))
    scores = torch.einsum("bnc,bnd->bcd", keys, query) / 2.0  # √d_s with d_s = 4
    torch.testing.assert_close(attn, torch.softmax(scores, dim=1))
    torch.testing.assert_close(hand, torch.einsum("bnd,bcd->bnc", values, attn))
    # Inside the network the regressors read the 4-d attention features (no_attention: the 256-d features).
    net = Ev2HandsNet()
    assert net.regressors[0].sa.in_channels == 4
    assert Ev2HandsNet(attention="none").regressors[0].sa.in_channels == 256


def test_factored_attention_equals_attention_on_the_formed_query() -> None:
    torch.manual_seed(1)
    hidden, keys, values = torch.randn(2, 60, 24), torch.randn(2, 60, 4), torch.randn(2, 60, 16)
    weight, bias = torch.randn(16, 24), torch.randn(16)
    attention = FeatureWiseAttention()
    hand, attn = attention(hidden @ weight.t() + bias, keys, values)
    keys_hidden = keys.transpose(1, 2) @ hidden
    hand_f, attn_f = attention.forward_factored(keys_hidden, weight, bias, keys, values)
    torch.testing.assert_close(attn_f, attn)
    torch.testing.assert_close(hand_f, hand)
    # The query bias matters through Σ_n keys (a factoring that dropped it would differ).
    _, no_bias = attention.forward_factored(keys_hidden, weight, torch.zeros(16), keys, values)
    assert not torch.allclose(no_bias, attn)


@pytest.mark.parametrize("num", [300, 5000], ids=["one_block", "row_blocks"])
def test_keyed_hidden_of_a_head_reduces_its_output(num: int) -> None:
    torch.manual_seed(2)
    head = MLPHead(32, [48], 40, dropout=0.1, final_bn=True)
    randomize_for_comparison(head)
    head.eval()
    x, keys = torch.randn(3, num, 32), torch.randn(3, num, 4)
    with torch.no_grad():
        keyed, weight, bias = head.fused_keyed_hidden(x, keys)
        want = keys.transpose(1, 2) @ head(x)
    assert keyed.shape == (3, 4, 48)
    got = keyed @ weight.t() + keys.sum(1)[:, :, None] * bias
    torch.testing.assert_close(got, want, atol=1e-3, rtol=1e-4)


def _conv_bn(c_in: int, widths: list[int]) -> int:
    total = 0
    for c_out in widths:
        total += c_in * c_out + c_out + 2 * c_out  # conv weight + bias, BN affine
        c_in = c_out
    return total


def test_parameter_count_paper() -> None:
    """Count of the official layer table (ev2hands_official.md §3) vs ours."""
    official = (
        _conv_bn(8, [32, 32, 64])
        + _conv_bn(8, [64, 64, 128])
        + _conv_bn(8, [64, 96, 128])
        + _conv_bn(323, [128, 128, 256])
        + _conv_bn(323, [128, 196, 256])
        + _conv_bn(515, [256, 512, 1024])
        + _conv_bn(1536, [256, 256])
        + _conv_bn(576, [256, 128])
        + _conv_bn(128, [128, 128, 256])
        + (256 * 256 + 256 + 512 + 256 * 4 + 4)  # seg head
        + 2 * 2 * (256 * 256 * 3 + 256 + 512)  # two query branches, k=3 convs + BN
        + 2
        * (  # two regressors
            _conv_bn(7, [128, 128, 256])
            + _conv_bn(7, [128, 196, 256])
            + _conv_bn(515, [256, 512])
            + 512 * 1024
            + 1024
            + 2048
            + 1024 * 22
            + 22
        )
    )
    assert 4.45e6 < official < 4.55e6  # "about 4.5 M"
    net = Ev2HandsNet()
    ours = sum(p.numel() for p in net.parameters())
    k1_query = 2 * 2 * 256 * 256 * 2  # our per-point (k=1) query MLPs have a third of the k=3 weights
    presence = 2 * (1024 + 1)
    assert ours == official - k1_query + presence
    small = sum(p.numel() for p in Ev2HandsNet(size="small").parameters())
    assert small < ours / 8


def test_state_dict_excludes_hand_model() -> None:
    net = Ev2HandsNet(size="small")
    state = net.state_dict()
    assert not any(k.startswith("hand_models") for k in state)
    assert not any(778 in v.shape or 1538 in v.shape for v in state.values())
    assert {"prior_global_orient", "prior_hand_pose", "prior_betas", "prior_transl"} <= set(state)
    # The hand layers are there (and move with .to()), only as non-persistent buffers.
    assert sum(b.numel() for b in net.hand_models.buffers()) > 778 * 3
    other = Ev2HandsNet(size="small", hand_model_path="standin")
    other.load_state_dict(state, strict=True)
    lnes_state = LNESNet(size="small").state_dict()
    assert not any(k.startswith("hand_models") for k in lnes_state)


def _prior(num_pca: int = 6) -> dict[str, torch.Tensor]:
    gen = torch.Generator().manual_seed(7)
    return {
        "global_orient": torch.tensor([[1.2, 0.3, -0.4], [0.9, -0.5, 2.4]]),
        "hand_pose": torch.randn(2, num_pca, generator=gen) * 0.5,
        "betas": torch.randn(2, 10, generator=gen) * 0.5,
        "transl": torch.tensor([[-0.08, 0.02, 0.45], [0.07, -0.01, 0.5]]),
    }


@pytest.mark.parametrize("rotation", ["axis_angle", "rot6d"])
@pytest.mark.parametrize("network", ["ev2hands", "lnes"])
def test_output_prior(rotation: str, network: str) -> None:
    torch.manual_seed(0)
    if network == "ev2hands":
        net = Ev2HandsNet(size="small", rotation=rotation)
        inputs = make_points(3, 384)
    else:
        net = LNESNet(size="small", rotation=rotation)
        inputs = torch.rand(3, 2, 64, 80)
    prior = _prior()
    net.set_output_prior(**prior)
    expected = torch.stack(
        [
            load_hand_model(side)(**{k: v[i : i + 1] for k, v in prior.items()}).joints[0]
            for i, side in enumerate(("left", "right"))
        ]
    )
    for mode in ("train", "eval"):
        net.train(mode == "train")
        with torch.no_grad():
            out = net(inputs)
        err = (out["joints"] - expected).norm(dim=-1).max()
        assert err < 3e-3, f"{mode}: {err * 1000:.2f} mm"
        torch.testing.assert_close(out["transl"], prior["transl"].expand(3, 2, 3), atol=1e-3, rtol=0)
    assert torch.equal(net.state_dict()["prior_transl"], prior["transl"])
    with pytest.raises(ValueError, match="betas"):
        net.set_output_prior(prior["global_orient"], prior["hand_pose"], torch.zeros(2, 9), prior["transl"])


def test_rot6d_round_trip() -> None:
    from ev2hands.hands.rotations import axis_angle_to_matrix

    rot = axis_angle_to_matrix(torch.randn(20, 3))
    torch.testing.assert_close(rot6d_to_matrix(matrix_to_rot6d(rot)), rot, atol=1e-5, rtol=1e-5)
    m = rot6d_to_matrix(torch.randn(20, 6))
    torch.testing.assert_close(m.transpose(-1, -2) @ m, torch.eye(3).expand(20, 3, 3), atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(torch.linalg.det(m), torch.ones(20))


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(size="small"),
        dict(size="small", attention="none", in_channels=4),
        dict(size="small", attention="feature_wise_concat", rotation="rot6d"),
        dict(size="paper", sa1_npoint=64, sa2_npoint=16, reg_npoint=32),
        dict(size="paper", attention="feature_wise_concat", sa1_npoint=64, sa2_npoint=16, reg_npoint=32),
    ],
    ids=["small", "small_none_raw", "small_concat_rot6d", "paper_widths", "paper_concat"],
)
def test_fused_path_equals_plain_and_reference(kwargs: dict) -> None:
    torch.manual_seed(1)
    net = Ev2HandsNet(**kwargs)
    randomize_for_comparison(net)
    net.eval()
    points = make_points(2, 256, net.in_channels, seed=4)
    with torch.no_grad():
        fused = net(points)
        plain = net.fuse_for_inference(False)(points)
        net.fuse_for_inference(True)
        ref = reference_forward(net, points)
    assert fused.keys() == plain.keys() == ref.keys()
    for key in fused:
        scale = max(1.0, ref[key].abs().max().item())
        torch.testing.assert_close(fused[key], ref[key], atol=1e-4 * scale, rtol=0, msg=key)
        torch.testing.assert_close(plain[key], ref[key], atol=1e-4 * scale, rtol=0, msg=key)
    assert fused["seg_logits"].abs().max() > 1e-2 and fused["hand_pose"].std() > 1e-2  # not trivially equal


def test_bf16_autocast_fused_path_stays_close_to_fp32() -> None:
    torch.manual_seed(3)
    net = Ev2HandsNet(size="small").eval()
    randomize_for_comparison(net)
    points = make_points(2, 512, seed=4)
    with torch.no_grad():
        fp32 = net(points)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            bf16 = net(points)
    assert bf16["seg_logits"].dtype == torch.bfloat16  # the heads really ran in bf16
    for key in ("joints", "transl", "global_orient"):
        assert torch.isfinite(bf16[key]).all()
    shift = (bf16["joints"].float() - fp32["joints"]).norm(dim=-1)
    assert shift.max() < 2e-3  # metres
    assert shift.max() > 0  # not silently computed in float32


def test_concat_regressors_read_the_features_and_the_attention_output() -> None:
    """``feature_wise_concat``: each regressor reads ``[F ‖ H]``, the backbone's features with the hand's
    attention output appended (the paper's variant reads H only); plain path equals the reference."""
    torch.manual_seed(2)
    concat = Ev2HandsNet(size="small", attention="feature_wise_concat").eval()
    paper = Ev2HandsNet(size="small").eval()
    assert concat.regressors[0].sa.in_channels == concat.feature_dim + concat.num_classes
    assert paper.regressors[0].sa.in_channels == paper.num_classes
    randomize_for_comparison(concat)
    points = make_points(2, 256, seed=5)
    backbone: list[torch.Tensor] = []
    regressor_inputs: list[torch.Tensor] = []
    hooks = [
        concat.fp1.register_forward_hook(lambda _m, _a, out: backbone.append(out)),
        concat.regressors[0].sa.register_forward_pre_hook(lambda _m, args: regressor_inputs.append(args[1])),
    ]
    with torch.no_grad():
        concat(points)
    for hook in hooks:
        hook.remove()
    feats, dim = regressor_inputs[0], concat.feature_dim
    assert feats.shape == (2, 256, dim + 4)
    torch.testing.assert_close(feats[..., :dim], backbone[0])  # F first
    with torch.no_grad():
        seg = concat.seg_head(backbone[0])
        h, _ = concat.attention(concat.query[0](backbone[0]), seg, backbone[0])
    torch.testing.assert_close(feats[..., dim:], h, atol=1e-4, rtol=0)  # then the left hand's H
    assert h.abs().max() > 1e-3


def test_rot6d_decoding_equals_the_hand_layer_at_its_axis_angle() -> None:
    """The rot6d head rotates the zero-rotation hand about its root joint: the same joints and vertices as the
    hand layer run at the output ``global_orient``, also near a half turn, with finite gradients."""
    torch.manual_seed(0)
    net = Ev2HandsNet(size="small", rotation="rot6d")
    prior = _prior()
    prior["global_orient"] = torch.tensor([[0.0, 3.1, 0.0], [1.2, 0.3, -0.4]])  # left: 3.1 rad, near π
    net.set_output_prior(**prior)
    raw = (torch.randn(5, 2, net.raw_dim) * 0.3).requires_grad_(True)
    out = net.decode(raw)
    for i, side in enumerate(("left", "right")):
        hand = load_hand_model(side)
        expected = hand(
            global_orient=out["global_orient"][:, i].detach(),
            hand_pose=out["hand_pose"][:, i].detach(),
            betas=out["betas"][:, i].detach(),
            transl=out["transl"][:, i].detach(),
        )
        torch.testing.assert_close(out["joints"][:, i].detach(), expected.joints, atol=2e-5, rtol=0)
        torch.testing.assert_close(out["vertices"][:, i].detach(), expected.vertices, atol=2e-5, rtol=0)
    matrix = rot6d_to_matrix(out["rot6d"]).detach()
    from ev2hands.hands.rotations import axis_angle_to_matrix

    torch.testing.assert_close(axis_angle_to_matrix(out["global_orient"]).detach(), matrix, atol=1e-5, rtol=0)
    out["joints"].sum().backward()
    assert raw.grad is not None and torch.isfinite(raw.grad).all() and raw.grad[..., :6].abs().sum() > 0


@pytest.mark.parametrize("attention", ["feature_wise", "feature_wise_concat"])
def test_seg_key_grad_false_stops_regression_gradients_at_the_attention_keys(attention: str) -> None:
    """``seg_key_grad=False``: a loss on the hand outputs gives the segmentation head no gradient (its logits
    are detached where they are keys), while the paper's default sends it one; the outputs are unchanged."""
    points = make_points(2, 256, seed=3)
    grads, joints = {}, {}
    for key_grad in (True, False):
        torch.manual_seed(4)
        net = Ev2HandsNet(size="small", attention=attention, seg_key_grad=key_grad)
        randomize_for_comparison(net)
        out = net(points)
        out["joints"].square().sum().backward()
        grads[key_grad] = sum(p.grad.abs().sum() for p in net.seg_head.parameters() if p.grad is not None)
        joints[key_grad] = out["joints"].detach()
        assert net.regressors[0].head.layers[0].linear.weight.grad.abs().sum() > 0
    assert grads[True] > 0
    assert grads[False] == 0
    torch.testing.assert_close(joints[True], joints[False])


def test_global_context_appends_the_backbone_global_feature_to_the_regressor_heads() -> None:
    """``global_context=True``: each regressor head reads its own pooled feature with the backbone's
    group-all SA output appended; training and the fused inference path agree."""
    torch.manual_seed(6)
    net = Ev2HandsNet(size="small", global_context=True)
    randomize_for_comparison(net)
    base = Ev2HandsNet(size="small")
    head_in = net.regressors[0].head.layers[0].linear.in_features
    assert head_in == base.regressors[0].head.layers[0].linear.in_features + net.sa3.out_channels
    points = make_points(2, 256, seed=7)
    global_feats: list[torch.Tensor] = []
    head_inputs: list[torch.Tensor] = []
    hooks = [
        net.sa3.register_forward_hook(lambda _m, _a, out: global_feats.append(out)),
        net.regressors[1].head.register_forward_pre_hook(lambda _m, args: head_inputs.append(args[0])),
    ]
    net.eval()
    with torch.no_grad():
        plain = net.fuse_for_inference(False)(points)
        fused = net.fuse_for_inference(True)(points)
    for hook in hooks:
        hook.remove()
    torch.testing.assert_close(head_inputs[0][:, -net.sa3.out_channels :], global_feats[0])
    torch.testing.assert_close(fused["joints"], plain["joints"], atol=1e-4, rtol=0)
