"""Mirror test-time augmentation (``tta=mirror``): the network on a window and on its horizontal mirror.

The mirror is the one the training augmentation draws (``augment.mirror_prob``, docs/data.md): a
reflection ``x → −x`` of the camera frame about the principal point, which swaps the left and the right
hand. For the inputs it is exact at the representation level when the principal point is at the sensor
centre (``cx = W/2``, the synthetic and the mapped real cameras): pixel column ``i`` becomes ``W − 1 − i``,
i.e. the normalised ``x' = 2i/W − 1`` of an event cloud or raw points becomes ``−x' − 2/W``, and an LNES
image is flipped along its width. The point order is unchanged, so per-point outputs line up.

:class:`MirrorTTA` runs the wrapped network once on the batch and its mirror (one call, batch ``2B``), maps
the mirrored pass's outputs back (hands swapped; rotations ``M R M`` with ``M = diag(−1, 1, 1)``; the PCA
pose through the full pose into the other hand's basis; the translation about the shaped root joints;
:func:`ev2hands.hands.mirror.mirror_hand_params`), and merges the two in parameter space: the mean
rotation projected back onto SO(3), the mean PCA pose, shape and translation, the mean presence logit and
the mean per-point log-probabilities (labels 1 ↔ 2 swapped). The joints and meshes are then decoded from the
merged parameters by the network's own hand models, so parameters, joints and meshes stay consistent (what
the tracker smooths and draws). By construction the merged output is exactly mirror-equivariant: the
output on a mirrored window is the mirror of the output on the window.

It costs one more forward pass per window (about 2× the network's time).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from ev2hands.hands.mirror import HandParamSpace, mirror_axis_angle
from ev2hands.hands.rotations import axis_angle_to_matrix
from ev2hands.model.hand_head import rot6d_to_matrix

__all__ = ["TTA_MODES", "MirrorTTA", "mirror_input", "with_tta"]

TTA_MODES = ("none", "mirror")
_M = (-1.0, 1.0, 1.0)


def mirror_input(inputs: Tensor, width: int) -> Tensor:
    """The horizontal mirror of a batch of network inputs for a ``width``-pixel sensor (``cx = W/2``).

    ``(B,N,C)`` points (EC ``C=5``, raw ``C=4``; channel 0 is ``x' = 2x/W − 1``) → ``x' ↦ −x' − 2/W``;
    ``(B,2,H,W)`` LNES images → flipped along the last axis.
    """
    if inputs.dim() == 4:
        if inputs.shape[-1] != int(width):
            raise ValueError(f"mirror_input: LNES width {inputs.shape[-1]} is not the camera's {width}")
        return torch.flip(inputs, dims=(-1,))
    if inputs.dim() != 3:
        raise ValueError(
            f"mirror_input: expected (B,N,C) points or (B,2,H,W) images, got {tuple(inputs.shape)}"
        )
    out = inputs.clone()
    out[..., 0] = -inputs[..., 0] - 2.0 / float(width)
    return out


def _rotation_matrix(out: dict[str, Tensor]) -> Tensor:
    """The global rotation matrices ``(B,2,3,3)`` of a network output (its ``rot6d`` when it has one)."""
    return rot6d_to_matrix(out["rot6d"]) if "rot6d" in out else axis_angle_to_matrix(out["global_orient"])


def _pose_mirror_map(source: HandParamSpace, target: HandParamSpace, width: int) -> tuple[Tensor, Tensor]:
    """``(A (P,P), b (P,))`` with ``c_target = c_source @ A + b``: the PCA coefficients of the mirror of
    a ``source`` hand pose in the ``target`` basis (least squares, as ``mirror_hand_params``)."""
    eye = np.eye(width)
    origin = target.pose_coefficients(mirror_axis_angle(source.full_pose(np.zeros(width))), width)[0]
    columns = target.pose_coefficients(mirror_axis_angle(source.full_pose(eye)), width)[0] - origin
    return torch.from_numpy(columns).float(), torch.from_numpy(origin).float()


class MirrorTTA(nn.Module):
    """A network averaged with its mirrored self (module docstring); same input and output contract.

    Args:
        net: a :class:`~ev2hands.model.HandRegressionNet` (``Ev2HandsNet`` or ``LNESNet``).
        width: the training camera's width in pixels (the input's ``x`` normalisation).
        K: the training camera's intrinsics ``(3, 3)``; the principal point must be at ``x = W/2``.
    """

    def __init__(self, net: nn.Module, width: int, K: Any = None) -> None:
        super().__init__()
        if not hasattr(net, "decode_parameters") or not hasattr(net, "hand_models"):
            raise TypeError(f"MirrorTTA needs a HandRegressionNet, got {type(net).__name__}")
        if K is not None:
            cx = float(np.asarray(K, dtype=np.float64)[0, 2])
            if abs(cx - width / 2.0) > 1e-6:
                raise ValueError(
                    f"mirror TTA needs the principal point at the sensor centre (cx = {width / 2:g} px for a "
                    f"{width}-px sensor), got cx = {cx:g}: the mirror would not be the training one"
                )
        self.net = net
        self.width = int(width)
        self.in_channels = getattr(net, "in_channels", None)
        spaces = [HandParamSpace.from_model(hand) for hand in net.hand_models]
        P = int(net.num_pca_comps)
        maps = [_pose_mirror_map(spaces[1 - h], spaces[h], P) for h in (0, 1)]  # into hand h from 1-h
        self.register_buffer("pose_a", torch.stack([a for a, _ in maps]), persistent=False)
        self.register_buffer("pose_b", torch.stack([b for _, b in maps]), persistent=False)
        root_t = np.stack([s.root_template for s in spaces])  # (2,3)
        root_d = np.stack([s.root_shapedirs for s in spaces])  # (2,3,10)
        self.register_buffer("root_template", torch.from_numpy(root_t).float(), persistent=False)
        self.register_buffer("root_shapedirs", torch.from_numpy(root_d).float(), persistent=False)
        self.register_buffer("flip", torch.tensor(_M), persistent=False)

    def _root(self, betas: Tensor) -> Tensor:
        """Shaped root joints ``(B,2,3)`` of ``betas (B,2,10)`` (hand ``h`` with its own model)."""
        return self.root_template + torch.einsum("hkb,nhb->nhk", self.root_shapedirs, betas)

    def mirrored_parameters(self, out: dict[str, Tensor]) -> dict[str, Tensor]:
        """The parameters of the mirror image of ``out``'s hands, each on the other side's model:
        ``matrix (B,2,3,3)``, ``hand_pose``, ``betas``, ``transl`` (slot ``h`` from slot ``1 − h``)."""
        flip = self.flip
        swap = [1, 0]
        matrix = (flip[:, None] * _rotation_matrix(out) * flip[None, :])[:, swap]
        betas = out["betas"][:, swap]
        pose = out["hand_pose"][:, swap]
        pose = torch.einsum("nhp,hpq->nhq", pose, self.pose_a) + self.pose_b
        root_src = self._root(out["betas"])[:, swap]
        transl = (root_src + out["transl"][:, swap]) * flip - self._root(betas)
        return {"matrix": matrix, "hand_pose": pose, "betas": betas, "transl": transl}

    def forward(self, inputs: Tensor) -> dict[str, Tensor]:
        batch = inputs.shape[0]
        both = self.net(torch.cat([inputs, mirror_input(inputs, self.width)]))
        direct = {k: v[:batch] for k, v in both.items()}
        mirrored = {k: v[batch:] for k, v in both.items()}
        back = self.mirrored_parameters(mirrored)
        mean = 0.5 * (_rotation_matrix(direct) + back["matrix"])
        u, _, vh = torch.linalg.svd(mean)
        det = torch.linalg.det(u @ vh)
        fix = torch.ones_like(mean[..., 0])
        fix[..., -1] = det
        rotation = u @ torch.diag_embed(fix) @ vh
        out = self.net.decode_parameters(
            rotation,
            0.5 * (direct["hand_pose"] + back["hand_pose"]),
            0.5 * (direct["betas"] + back["betas"]),
            0.5 * (direct["transl"] + back["transl"]),
        )
        if "presence_logit" in direct:
            out["presence_logit"] = 0.5 * (direct["presence_logit"] + mirrored["presence_logit"][:, [1, 0]])
        if "seg_logits" in direct:
            classes = direct["seg_logits"].shape[-1]
            perm = list(range(classes))
            if classes >= 3:
                perm[1], perm[2] = 2, 1
            log_p = torch.log_softmax(direct["seg_logits"].float(), -1)
            log_q = torch.log_softmax(mirrored["seg_logits"].float(), -1)[..., perm]
            out["seg_logits"] = 0.5 * (log_p + log_q)
        return out


def with_tta(net: nn.Module, mode: str, camera: Any) -> nn.Module:
    """``net`` for ``mode="none"``, else ``MirrorTTA(net, camera width, camera K)``; ``camera`` is the
    training camera (a mapping with ``width`` and ``K``, or an object with those attributes)."""
    if mode not in TTA_MODES:
        raise ValueError(f"tta must be one of {list(TTA_MODES)}, got {mode!r}")
    if mode == "none":
        return net
    if camera is None:
        raise ValueError("tta=mirror needs the training camera (width and K), which the checkpoint lacks")
    get = camera.get if isinstance(camera, dict) else lambda key: getattr(camera, key)
    return MirrorTTA(net, int(get("width")), get("K"))
