"""The small network learns: one batch, joint L1 falls by a clear factor in 60 Adam steps.

(Dropout off: memorising one batch is the point; about 6 s on a quiet 2-core machine.)

The trajectory is not bit-identical across CPUs and thread counts (BLAS kernels and reduction orders
differ), and past ~40 steps the loss oscillates, so the assertion takes the best of the last 10 steps and a
factor 3. Measured L0 → L60 ratios of this loop (fixed seeds): AMD EPYC (issue 16, the suite's 2 torch
threads): 4.98× (69.2 → 13.9 mm); AMD EPYC (2-core dev machine), 1 torch thread: 7.80×, 2 threads: 8.86×;
the same loop on another problem draw (seeds + 1), 1 thread: 11.4×. At step 40 the three measured here lie
in 4.3–5.3×. The worst measured ratio is 1.66× above the threshold.
"""

from __future__ import annotations

import torch

from ev2hands.hands import load_hand_model
from ev2hands.model import Ev2HandsNet
from tests.model.conftest import make_points


def test_small_net_overfits_one_batch() -> None:
    torch.manual_seed(0)
    batch = 4
    gen = torch.Generator().manual_seed(1)
    params = {
        "global_orient": torch.randn(batch, 2, 3, generator=gen) * 0.6,
        "hand_pose": torch.randn(batch, 2, 6, generator=gen),
        "betas": torch.zeros(batch, 2, 10),
        "transl": torch.randn(batch, 2, 3, generator=gen) * 0.05 + torch.tensor([0.0, 0.0, 0.5]),
    }
    hands = [load_hand_model(side) for side in ("left", "right")]
    target = torch.stack([hands[i](**{k: v[:, i] for k, v in params.items()}).joints for i in range(2)], 1)
    net = Ev2HandsNet(size="small", seg_dropout=0.0, query_dropout=0.0, reg_dropout=0.0)
    net.set_output_prior(**{k: v.mean(0) for k, v in params.items()})
    points = make_points(batch, 160, seed=2)
    opt = torch.optim.Adam(net.parameters(), lr=3e-4)
    losses = []
    for _ in range(60):
        out = net(points)
        loss = (out["joints"] - target).abs().mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    best = min(losses[-10:])
    assert best < losses[0] / 3, f"joint L1 {losses[0] * 1000:.1f} mm → best of last 10 {best * 1000:.1f} mm"
