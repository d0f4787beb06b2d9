"""Benchmark: hand layer forward and forward+backward on CPU (stand-in model, float32).

Times ``HandModel.forward`` (PCA 6, all four parameter tensors given) at B=1 and B=128 with 1 and 2 torch
threads, median of repeats, and compares with (a) a naive LBS with a 16-step Python loop over the joints,
measured here, and (b) the reference number of building_blocks.md §1.2 (a pure-torch LBS, 1.0 ms at B=1 on a
2-core machine). Run: ``.venv/bin/python benchmarks/bench_hand_layer.py [--repeats N]``.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

import torch

from _machine import cpu_model, load_average, median_seconds  # same folder (run as a script)
from ev2hands.hands.layer import HandModel, load_hand_model
from ev2hands.hands.rotations import axis_angle_to_matrix

REFERENCE_FWD_B1_MS = 1.0


def naive_lbs(
    model: HandModel, go: torch.Tensor, hp: torch.Tensor, betas: torch.Tensor, transl: torch.Tensor
) -> torch.Tensor:
    """Straightforward LBS with one Python step per joint (the baseline)."""
    batch = go.shape[0]
    pose = model.full_pose(go, hp).view(batch, 16, 3)
    rot = axis_angle_to_matrix(pose)
    v_shaped = model.v_template + torch.einsum("vck,bk->bvc", model.shapedirs, betas)
    joints = torch.einsum("jv,bvc->bjc", model.J_regressor, v_shaped)
    feat = (rot[:, 1:] - torch.eye(3)).reshape(batch, 135)
    v_posed = v_shaped + (feat @ model.posedirs).view(batch, -1, 3)
    parents = [-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 0, 10, 11, 0, 13, 14]
    transforms = []
    for k in range(16):
        local = torch.zeros(batch, 4, 4)
        local[:, :3, :3] = rot[:, k]
        local[:, :3, 3] = joints[:, k] - (joints[:, parents[k]] if k else 0)
        local[:, 3, 3] = 1
        transforms.append(local if k == 0 else transforms[parents[k]] @ local)
    g = torch.stack(transforms, 1)
    rel = g.clone()
    rel[:, :, :3, 3] = g[:, :, :3, 3] - (g[:, :, :3, :3] @ joints.unsqueeze(-1)).squeeze(-1)
    t = torch.einsum("vj,bjxy->bvxy", model.lbs_weights, rel)
    verts = (t[:, :, :3, :3] @ v_posed.unsqueeze(-1)).squeeze(-1) + t[:, :, :3, 3]
    return verts + transl[:, None]


def median_ms(fn: Callable[[], object], repeats: int, warmup: int = 5) -> float:
    return median_seconds(fn, repeats, warmup)[0] * 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=50)
    args = parser.parse_args()
    model = load_hand_model("right")
    print(
        f"CPU: {cpu_model()}  load {load_average()}"
        f"  torch {torch.__version__}  model: {model.name} (float32, 6 PCA comps)"
    )
    print(
        f"{'threads':>7} {'B':>4} {'what':<22} {'ours ms':>9} {'naive ms':>9} {'naive/ours':>10}"
        f" {'vs ref 1.0 ms':>13}"
    )
    for threads in (1, 2):
        torch.set_num_threads(threads)
        for batch in (1, 128):
            g = torch.Generator().manual_seed(0)
            params = [
                torch.randn(batch, n, generator=g) * s for n, s in ((3, 1.0), (6, 1.0), (10, 1.0), (3, 0.1))
            ]

            grad_params = [p.clone().requires_grad_(True) for p in params]
            with torch.no_grad():
                gap = (model(*params).vertices - naive_lbs(model, *params)).abs().max().item()
            if gap > 1e-5:
                raise RuntimeError(f"naive LBS baseline differs from the layer by {gap:.2e} m")

            def fwd(params: list[torch.Tensor] = params) -> None:
                with torch.no_grad():
                    model(*params)

            def naive_fwd(params: list[torch.Tensor] = params) -> None:
                with torch.no_grad():
                    naive_lbs(model, *params)

            def fwd_bwd(params: list[torch.Tensor] = grad_params) -> None:
                model(*params).vertices.sum().backward()

            def naive_fwd_bwd(params: list[torch.Tensor] = grad_params) -> None:
                naive_lbs(model, *params).sum().backward()

            reps = args.repeats if batch == 1 else max(5, args.repeats // 5)
            for what, ours_fn, naive_fn in (
                ("forward", fwd, naive_fwd),
                ("forward+backward", fwd_bwd, naive_fwd_bwd),
            ):
                ours = median_ms(ours_fn, reps)
                naive = median_ms(naive_fn, reps)
                ref = f"{ours / REFERENCE_FWD_B1_MS:.2f}x" if (batch == 1 and what == "forward") else "-"
                print(
                    f"{threads:>7} {batch:>4} {what:<22} {ours:>9.3f} {naive:>9.3f} {naive / ours:>10.2f}"
                    f" {ref:>13}"
                )


if __name__ == "__main__":
    main()
