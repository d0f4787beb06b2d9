"""Cross-check against an independent implementation: smplx's MANO layer on the plain-numpy stand-in."""

from __future__ import annotations

import warnings
from pathlib import Path

import pytest
import torch

smplx = pytest.importorskip("smplx")

from ev2hands.hands import load_hand_model  # noqa: E402


@pytest.mark.parametrize("side", ["right", "left"])
@pytest.mark.parametrize(
    ("use_pca", "num_pca_comps", "flat_hand_mean"),
    [
        (True, 6, False),
        (True, 12, True),
        (False, 45, False),
        (False, 45, True),
    ],
)
def test_vertices_and_skeleton_match_smplx(
    plain_mano_dir: Path, side: str, use_pca: bool, num_pca_comps: int, flat_hand_mean: bool
) -> None:
    ours = load_hand_model(
        side,
        plain_mano_dir,
        num_pca_comps=num_pca_comps,
        use_pca=use_pca,
        flat_hand_mean=flat_hand_mean,
        dtype=torch.float64,
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref = smplx.MANO(
            model_path=str(plain_mano_dir),
            is_rhand=side == "right",
            use_pca=use_pca,
            num_pca_comps=num_pca_comps,
            flat_hand_mean=flat_hand_mean,
            dtype=torch.float64,
        )
    g = torch.Generator().manual_seed(7)
    batch = 6
    params = {
        "global_orient": torch.randn(batch, 3, generator=g, dtype=torch.float64),
        "hand_pose": torch.randn(batch, ours.pose_dim, generator=g, dtype=torch.float64)
        * (1.0 if use_pca else 0.4),
        "betas": torch.randn(batch, 10, generator=g, dtype=torch.float64),
        "transl": 0.2 * torch.randn(batch, 3, generator=g, dtype=torch.float64),
    }
    a, b = ours(**params), ref(**params)
    assert b.joints.shape == (batch, 16, 3)  # smplx returns the 16 skeleton joints, in metres
    assert (a.vertices - b.vertices).abs().max() < 1e-6
    assert (a.skeleton_joints - b.joints).abs().max() < 1e-6
    assert (a.vertices - a.vertices.mean(1, keepdim=True)).abs().max() > 0.05  # non-trivial hands compared
