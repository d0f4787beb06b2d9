"""The weighted loss set: every term named, weighted from config, skipped at weight 0, logged by name.

```python
from ev2hands.losses import LossSet

losses = LossSet.synthetic()                       # paper weights, synthetic pre-training
losses = LossSet.real(weights={"joints_2d": 2.0})  # fine-tuning set, one weight overridden
out = losses(outputs, batch)                       # LossOutput
out.total.backward(); out.terms["seg"], out.weighted["seg"], out.log_dict("train/loss")
```
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import torch
from torch import nn

from .terms import (
    InterhandJointsLoss,
    InterhandShapeLoss,
    InterhandTranslLoss,
    IntersectionLoss,
    Joints2DLoss,
    JointsLoss,
    LossTerm,
    ManoOrientLoss,
    ManoParamLoss,
    ManoRegularizer,
    PresenceLoss,
    SegmentationLoss,
)

__all__ = [
    "MODES",
    "OPTIONAL_OUTPUTS",
    "REAL_WEIGHTS",
    "SYNTHETIC_WEIGHTS",
    "TERM_NAMES",
    "LossOutput",
    "LossSet",
]

#: Every term, in the order they are computed and logged.
TERM_NAMES = (
    "joints",
    "joints_rel",
    "joints_2d",
    "mano_orient",
    "mano_pose",
    "mano_shape",
    "mano_transl",
    "seg",
    "interhand_shape",
    "interhand_joints",
    "interhand_transl",
    "intersection",
    "regularizer",
    "presence",
)

#: Synthetic pre-training (paper Sec. 3.4): λjoints 0.01 (on mm), λMANO 10, λseg 1, λinterhand 100,
#: λisec 100, L_reg unweighted; presence (not in the paper) 1.
SYNTHETIC_WEIGHTS: dict[str, float] = {
    "joints": 0.01,
    "joints_rel": 0.01,
    "joints_2d": 0.0,
    "mano_orient": 10.0,
    "mano_pose": 10.0,
    "mano_shape": 10.0,
    "mano_transl": 10.0,
    "seg": 1.0,
    "interhand_shape": 100.0,
    "interhand_joints": 100.0,
    "interhand_transl": 100.0,
    "intersection": 100.0,
    "regularizer": 1.0,
    "presence": 1.0,
}

#: Real-data fine-tuning (paper Eq. 9 plus root-relative 3D joints and presence): no segmentation, no MANO
#: targets, no absolute 3D joints; 2D reprojection with each recording's own K (weight 1 on pixels, as the
#: official code); inter-hand translation needs MANO targets, so it is off.
REAL_WEIGHTS: dict[str, float] = {
    **{name: 0.0 for name in TERM_NAMES},
    "joints_rel": 0.01,
    "joints_2d": 1.0,
    "interhand_shape": 100.0,
    "interhand_joints": 100.0,
    "intersection": 100.0,
    "regularizer": 1.0,
    "presence": 1.0,
}

MODES: dict[str, dict[str, float]] = {"synthetic": SYNTHETIC_WEIGHTS, "real": REAL_WEIGHTS}

#: Network outputs that some variants do not have; a term that needs one is skipped when it is absent
#: (the LNES baseline has no ``seg_logits``; ``presence=False`` networks no ``presence_logit``).
OPTIONAL_OUTPUTS = frozenset({"seg_logits", "presence_logit"})


@dataclass
class LossOutput:
    """Result of :class:`LossSet`: ``total`` (scalar, differentiable), the computed terms unweighted
    (``terms``) and multiplied by their weights (``weighted``), and the names of terms skipped because the
    network lacks an optional output (``skipped``)."""

    total: torch.Tensor
    terms: dict[str, torch.Tensor] = field(default_factory=dict)
    weighted: dict[str, torch.Tensor] = field(default_factory=dict)
    skipped: tuple[str, ...] = ()

    def log_dict(self, prefix: str = "loss", weighted: bool = False) -> dict[str, torch.Tensor]:
        """``{prefix: total, f"{prefix}/{name}": value}`` (detached) for the logger; unweighted by default."""
        values = self.weighted if weighted else self.terms
        out = {prefix: self.total.detach()}
        out.update({f"{prefix}/{name}": value.detach() for name, value in values.items()})
        return out


def _weights(mode: str, overrides: Mapping[str, Any] | None) -> dict[str, float]:
    if mode not in MODES:
        raise ValueError(f"LossSet mode: expected one of {sorted(MODES)}, got {mode!r}")
    weights = dict(MODES[mode])
    for name, value in (overrides or {}).items():
        if name not in weights:
            raise ValueError(f"loss weight '{name}': unknown term; the terms are {list(TERM_NAMES)}")
        try:
            number = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"loss weight '{name}': expected a number, got {value!r}") from None
        if not (math.isfinite(number) and number >= 0):
            raise ValueError(f"loss weight '{name}': expected a finite number >= 0, got {value!r}")
        weights[name] = number
    return weights


class LossSet(nn.Module):
    """All loss terms with their weights; ``forward(outputs, batch) -> LossOutput``.

    A term with weight 0 is not computed at all. Terms whose optional network output is missing
    (``seg_logits`` for LNES, ``presence_logit``) are skipped and listed in ``LossOutput.skipped``.
    Every constructor argument is a primitive (they go into checkpoint hyper-parameters).

    Args:
        mode: ``"synthetic"`` (pre-training) or ``"real"`` (fine-tuning): the default weights
            (:data:`SYNTHETIC_WEIGHTS`, :data:`REAL_WEIGHTS`).
        weights: overrides ``{term: weight}``; unknown names raise ``ValueError`` listing the terms.
        seg_class_weights: cross-entropy class weights for labels 0 background, 1 left, 2 right, 3 no class.
        seg_ignore_labels: labels that are not supervised (default: 3, the paper's "no class").
        penetration_sigma: cone height of the intersection loss, metres. Default 0.5 with
            ``penetration_exponent=8``: the field of torch-mesh-isect as the official code calls it, the one
            the paper's λisec = 100 was tuned with. The textbook field (``sigma=5e-3, exponent=4``) is about
            10³× larger on the same collisions; lower ``weights["intersection"]`` (≈ 0.1) with it.
        penetration_exponent: power of the conic field, 2, 4 or 8.
        reg_pose, reg_shape: λθ and λβ of the Tikhonov regulariser.
        min_depth_m: depth clamp of the 2D reprojection (metres).
        hand_model_path: hand model whose faces the intersection loss uses (must match the network's).
    """

    def __init__(
        self,
        mode: str = "synthetic",
        weights: Mapping[str, float] | None = None,
        seg_class_weights: Sequence[float] = (1.0, 30.0, 30.0, 10.0),
        seg_ignore_labels: Sequence[int] = (3,),
        penetration_sigma: float = 0.5,
        penetration_exponent: int = 8,
        reg_pose: float = 0.025,
        reg_shape: float = 25.0,
        min_depth_m: float = 0.01,
        hand_model_path: str | None = None,
    ) -> None:
        super().__init__()
        self.mode = mode
        self.weights = _weights(mode, weights)
        terms: dict[str, LossTerm] = {
            "joints": JointsLoss(relative=False),
            "joints_rel": JointsLoss(relative=True),
            "joints_2d": Joints2DLoss(min_depth_m=min_depth_m),
            "mano_orient": ManoOrientLoss(),
            "mano_pose": ManoParamLoss("hand_pose", "l2", name="mano_pose"),
            "mano_shape": ManoParamLoss("betas", "l2", name="mano_shape"),
            "mano_transl": ManoParamLoss("transl", "l1", name="mano_transl"),
            "seg": SegmentationLoss(tuple(seg_class_weights), tuple(seg_ignore_labels)),
            "interhand_shape": InterhandShapeLoss(),
            "interhand_joints": InterhandJointsLoss(),
            "interhand_transl": InterhandTranslLoss(),
            "intersection": IntersectionLoss(
                sigma=penetration_sigma, exponent=penetration_exponent, hand_model_path=hand_model_path
            ),
            "regularizer": ManoRegularizer(reg_pose=reg_pose, reg_shape=reg_shape),
            "presence": PresenceLoss(),
        }
        self.terms = nn.ModuleDict(terms)

    @classmethod
    def synthetic(cls, **kwargs: Any) -> LossSet:
        """The synthetic pre-training set (paper weights); ``kwargs`` as the constructor."""
        return cls(mode="synthetic", **kwargs)

    @classmethod
    def real(cls, **kwargs: Any) -> LossSet:
        """The real-data fine-tuning set (2D reprojection with each sample's K, no segmentation)."""
        return cls(mode="real", **kwargs)

    @property
    def active(self) -> tuple[str, ...]:
        """Names of the terms with a non-zero weight, in computation order."""
        return tuple(name for name in TERM_NAMES if self.weights[name] > 0)

    def extra_repr(self) -> str:
        return f"mode={self.mode!r}, active={list(self.active)}"

    def forward(self, outputs: Mapping[str, Any], batch: Mapping[str, Any]) -> LossOutput:
        """Weighted sum of the active terms on network ``outputs`` and a collated ``batch``."""
        terms: dict[str, torch.Tensor] = {}
        weighted: dict[str, torch.Tensor] = {}
        skipped: list[str] = []
        for name in self.active:
            term = self.terms[name]
            missing = [key for key in term.outputs_needed if key not in outputs]
            if missing:
                if all(key in OPTIONAL_OUTPUTS for key in missing):
                    skipped.append(name)
                    continue
                raise ValueError(f"loss term '{name}': outputs has no {missing} (keys: {sorted(outputs)})")
            value = term(outputs, batch)
            terms[name] = value
            weighted[name] = value * self.weights[name]
        if weighted:
            values = list(weighted.values())
            total = values[0]
            for value in values[1:]:
                total = total + value
        else:
            reference = next((v for v in outputs.values() if isinstance(v, torch.Tensor)), None)
            total = torch.zeros((), device=None if reference is None else reference.device)
        return LossOutput(total=total, terms=terms, weighted=weighted, skipped=tuple(skipped))
