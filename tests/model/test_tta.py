"""Mirror test-time augmentation: the input mirror is the training mirror, the merged output is exactly
mirror-equivariant, and the parameter mirror agrees with ev2hands.hands.mirror.mirror_hand_params."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ev2hands.data.encode import encode_window
from ev2hands.events.geometric import GeometricTransform, warp_events
from ev2hands.events.stream import EventStream
from ev2hands.hands.mirror import HandParamSpace, mirror_hand_params
from ev2hands.model import build_network
from ev2hands.model.tta import MirrorTTA, mirror_input, with_tta

from .conftest import make_points, randomize_for_comparison

W, H = 64, 48
K = np.array([[60.0, 0.0, W / 2], [0.0, 60.0, H / 2], [0.0, 0.0, 1.0]])
FLIP = torch.tensor([-1.0, 1.0, 1.0])


def _net(rotation: str = "rot6d", name: str = "ev2hands") -> torch.nn.Module:
    net = build_network({"name": name, "size": "small", "rotation": rotation})
    randomize_for_comparison(net, seed=3)
    return net.eval()


def test_input_mirror_is_the_training_mirror_of_the_events() -> None:
    rng = np.random.default_rng(0)
    n = 300
    stream = EventStream(
        rng.integers(0, W, n).astype(np.uint16), rng.integers(0, H, n).astype(np.uint16),
        np.sort(rng.integers(0, 2000, n)).astype(np.int64), rng.choice([-1, 1], n).astype(np.int8), W, H,
    )  # fmt: skip
    mirrored = warp_events(stream, K, GeometricTransform(np.eye(3), True))
    assert len(mirrored) == n  # the mirror about cx = W/2 keeps every event on the sensor
    for rep, channels in (("ec", 5), ("raw", 4)):
        kwargs = {"representation": rep, "num_points": 4096, "seed": 0}
        a, _ = encode_window(stream.x, stream.y, stream.t, stream.p, W, H, **kwargs)
        b, _ = encode_window(mirrored.x, mirrored.y, mirrored.t, mirrored.p, W, H, **kwargs)
        assert a.shape[-1] == channels
        ours = mirror_input(torch.from_numpy(a)[None], W)[0].numpy()
        rows = lambda x: {tuple(np.round(r, 5)) for r in x}  # noqa: E731 (resampling repeats points)
        assert rows(ours) == rows(b)
        back = mirror_input(mirror_input(torch.from_numpy(a)[None], W), W)[0].numpy()
        np.testing.assert_allclose(back, a, atol=1e-6)


def test_lnes_input_mirror_flips_the_width() -> None:
    images = torch.rand(2, 2, H, W)
    out = mirror_input(images, W)
    assert torch.equal(out[..., 0], images[..., -1])
    with pytest.raises(ValueError, match="width"):
        mirror_input(images, W + 1)


@pytest.mark.parametrize("rotation", ["rot6d", "axis_angle"])
def test_parameter_mirror_matches_mirror_hand_params(rotation: str) -> None:
    net = _net(rotation)
    tta = MirrorTTA(net, W, K)
    with torch.no_grad():
        out = net(make_points(3, 256, seed=1))
    back = tta.mirrored_parameters(out)
    spaces = [HandParamSpace.from_model(hand) for hand in net.hand_models]
    for h in (0, 1):
        src = 1 - h
        ref = mirror_hand_params(
            out["global_orient"][:, src].double().numpy(), out["hand_pose"][:, src].double().numpy(),
            out["betas"][:, src].double().numpy(), out["transl"][:, src].double().numpy(),
            spaces[src], spaces[h],
        )  # fmt: skip
        np.testing.assert_allclose(back["hand_pose"][:, h].numpy(), ref.hand_pose, atol=1e-4)
        np.testing.assert_allclose(back["transl"][:, h].numpy(), ref.transl, atol=1e-5)
        np.testing.assert_allclose(back["betas"][:, h].numpy(), ref.betas, atol=1e-6)
        from ev2hands.hands.rotations import axis_angle_to_matrix

        ref_matrix = axis_angle_to_matrix(torch.from_numpy(ref.global_orient).float())
        np.testing.assert_allclose(back["matrix"][:, h].numpy(), ref_matrix.numpy(), atol=1e-4)
        # the other model posed with the mirrored parameters is the mirrored hand
    decoded = net.decode_parameters(back["matrix"], back["hand_pose"], back["betas"], back["transl"])
    expected = out["joints"][:, [1, 0]] * FLIP
    assert (decoded["joints"] - expected).abs().max() < 2e-3  # metres; the PCA projection residual


@pytest.mark.parametrize("name", ["ev2hands", "lnes"])
def test_merged_output_is_mirror_equivariant(name: str) -> None:
    net = _net(name=name)
    tta = MirrorTTA(net, W, K).eval()
    x = torch.rand(2, 2, H, W) if name == "lnes" else make_points(2, 256, seed=2)
    with torch.no_grad():
        a, b = tta(x), tta(mirror_input(x, W))
        plain = net(x)
    assert (b["joints"] - a["joints"][:, [1, 0]] * FLIP).abs().max() < 2e-3
    assert (b["vertices"] - a["vertices"][:, [1, 0]] * FLIP).abs().max() < 2e-3
    torch.testing.assert_close(b["presence_logit"], a["presence_logit"][:, [1, 0]], atol=1e-5, rtol=0)
    if "seg_logits" in a:
        torch.testing.assert_close(b["seg_logits"], a["seg_logits"][..., [0, 2, 1, 3]], atol=1e-4, rtol=0)
    # it is not the plain output: the mirrored pass changed it
    assert (a["joints"] - plain["joints"]).abs().max() > 1e-4
    # joints and meshes come from the merged parameters
    again = net.decode_parameters(net_matrix(a), a["hand_pose"], a["betas"], a["transl"])
    torch.testing.assert_close(again["joints"], a["joints"], atol=1e-5, rtol=0)


def net_matrix(out: dict[str, torch.Tensor]) -> torch.Tensor:
    from ev2hands.hands.rotations import axis_angle_to_matrix

    return axis_angle_to_matrix(out["global_orient"])


def test_with_tta_modes_and_errors() -> None:
    net = _net()
    camera = {"width": W, "height": H, "K": K.tolist()}
    assert with_tta(net, "none", camera) is net
    assert isinstance(with_tta(net, "mirror", camera), MirrorTTA)
    with pytest.raises(ValueError, match="tta must be one of"):
        with_tta(net, "flip", camera)
    with pytest.raises(ValueError, match="training camera"):
        with_tta(net, "mirror", None)
    off = K.copy()
    off[0, 2] += 3
    with pytest.raises(ValueError, match="principal point"):
        with_tta(net, "mirror", {"width": W, "K": off.tolist()})
    # the wrapper holds no tensors of its own in a state dict (checkpoints stay the network's)
    assert set(MirrorTTA(net, W, K).state_dict()) == {f"net.{k}" for k in net.state_dict()}
