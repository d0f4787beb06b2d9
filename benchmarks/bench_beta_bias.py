"""Where the synthetic loss set's optimum puts β (and θ), and what that costs in millimetres.

The network is taken out of the picture: for GT hands drawn like the generator's subjects (β ~ N(0, 0.8²)
clipped to ±2, both hands sharing it, ``ev2hands.synth.motion.subjects``; PCA pose ~ N(0, 0.8²); random
global rotation; hands 0.45–0.6 m in front of the camera) every prediction is set to its GT except β and
θ, which are optimised directly (Adam, cosine-decayed step) under the composed ``loss=NAME`` config's
:class:`ev2hands.losses.LossSet`, decoded through the hand layer. Segmentation, presence and the
intersection terms are off (they do not depend on β and θ here, or only through rare GT contacts). Printed:
the regression slope of the optimum on the GT (1 = unbiased; ``λ_MANO/(λ_MANO + λβ)`` without joint terms),
and the 3D error of the optimum against the GT (joints absolute and root-relative, mean vertex error), in mm.

Run: `.venv/bin/python benchmarks/bench_beta_bias.py [--loss paper_literal synthetic] [--samples 32]`.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from _machine import cpu_model  # same folder (run as a script)
from ev2hands.hands.layer import load_hand_model
from ev2hands.losses import LossSet
from ev2hands.paths import CONF_DIR
from ev2hands.synth.motion.subjects import make_subjects

OFF = {"seg": 0.0, "presence": 0.0, "intersection": 0.0}


def loss_config(case: str, reg_shape: float | None) -> dict:
    """The composed loss config of ``case`` (real conf values) with the β-independent terms switched off.

    ``case``: a loss group name (``paper_literal`` → ``loss=paper_literal``) or comma-separated overrides of
    the train config (``+experiment=quickstart,loss.reg_shape=25``).
    """
    overrides = case.split(",") if "=" in case else [f"loss={case}"]
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose(config_name="train", overrides=overrides)
    loss = OmegaConf.to_container(cfg.loss, resolve=True)
    assert isinstance(loss, dict)
    loss["weights"] = {**loss["weights"], **OFF}
    loss.pop("seg_warmup_steps", None)  # the trainer's, not a LossSet argument
    if reg_shape is not None:
        loss["reg_shape"] = reg_shape
    return loss


def gt_batch(samples: int, seed: int) -> dict[str, torch.Tensor]:
    """``samples`` two-hand GT parameter sets (train subjects, both hands sharing β)."""
    gen = torch.Generator().manual_seed(seed)
    betas = torch.as_tensor(np.stack([s.betas for s in make_subjects("train", samples, seed=seed)]))
    orient = torch.randn(samples, 2, 3, generator=gen)
    orient = orient / orient.norm(dim=-1, keepdim=True) * torch.rand(samples, 2, 1, generator=gen) * math.pi
    transl = torch.stack(
        [
            torch.rand(samples, 2, generator=gen) * 0.2 - 0.1,
            torch.rand(samples, 2, generator=gen) * 0.2 - 0.1,
            torch.rand(samples, 2, generator=gen) * 0.15 + 0.45,
        ],
        -1,
    )
    transl[:, 0, 0] -= 0.1  # left hand on the left
    transl[:, 1, 0] += 0.1
    return {
        "global_orient": orient.float(),
        "hand_pose": (torch.randn(samples, 2, 6, generator=gen) * 0.8).float(),
        "betas": betas[:, None].expand(samples, 2, 10).float().contiguous(),
        "transl": transl.float(),
    }


def decode(hands: list, params: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
    out = [hands[i](**{k: v[:, i] for k, v in params.items()}) for i in range(2)]
    return torch.stack([o.joints for o in out], 1), torch.stack([o.vertices for o in out], 1)


def optimum(loss_set: LossSet, hands: list, gt: dict, batch: dict, steps: int) -> dict[str, torch.Tensor]:
    """β and θ minimising ``loss_set`` with every other prediction at its GT, started at 0 (the prior)."""
    free = {key: torch.zeros_like(gt[key]).requires_grad_() for key in ("betas", "hand_pose")}
    opt = torch.optim.Adam(free.values(), lr=0.05)
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda s: 0.002 + 0.998 * 0.5 * (1 + math.cos(math.pi * s / steps))
    )
    for _ in range(steps):
        params = {**gt, **free}
        joints, vertices = decode(hands, params)
        total = loss_set({**params, "joints": joints, "vertices": vertices}, batch).total
        opt.zero_grad()
        (total * len(gt["betas"])).backward()  # the samples are independent: the mean's optimum, per sample
        opt.step()
        sched.step()
    return {k: v.detach() for k, v in free.items()}


def slope(pred: torch.Tensor, target: torch.Tensor) -> float:
    """Least-squares slope of ``pred`` on ``target`` through 0."""
    return float((pred * target).sum() / (target * target).sum())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument(
        "--loss",
        nargs="+",
        default=[
            "paper_literal",
            "synthetic",
            "+experiment=quickstart,loss.reg_shape=25",
            "+experiment=quickstart",
        ],
        help="loss group names or comma-separated train-config overrides",
    )
    parser.add_argument("--reg-shape", nargs="*", type=float, default=[], help="extra λβ values on --loss[0]")
    parser.add_argument("--samples", type=int, default=32)
    parser.add_argument("--steps", type=int, default=600)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.manual_seed(args.seed)
    hands = [load_hand_model(side) for side in ("left", "right")]
    gt = gt_batch(args.samples, args.seed)
    with torch.no_grad():
        gt_joints, gt_vertices = decode(hands, gt)
    batch = {
        **gt,
        "joints": gt_joints,
        "present": torch.ones(args.samples, 2, dtype=torch.bool),
        "has_mano": torch.ones(args.samples, dtype=torch.bool),
    }
    runs = [(name, None) for name in args.loss] + [(args.loss[0], r) for r in args.reg_shape]
    print(f"{cpu_model()}; hand model {hands[0].name}; {args.samples} samples × 2 hands, {args.steps} steps")
    print(
        "| loss | λ_MANO (β) | λβ | β slope | θ slope | MPJPE (mm) | root-rel. MPJPE (mm) | vertex (mm) | s |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for name, reg_shape in runs:
        cfg = loss_config(name, reg_shape)
        loss_set = LossSet(**cfg)
        start = time.perf_counter()
        best = optimum(loss_set, hands, gt, batch, args.steps)
        with torch.no_grad():
            joints, vertices = decode(hands, {**gt, **best})
        vert = (vertices - gt_vertices).norm(dim=-1).mean() * 1000
        err = (joints - gt_joints).norm(dim=-1) * 1000
        rel = ((joints - joints[:, :, :1]) - (gt_joints - gt_joints[:, :, :1])).norm(dim=-1)[:, :, 1:] * 1000
        label = name if reg_shape is None else f"{name}, reg_shape={reg_shape:g}"
        print(
            f"| {label} | {cfg['weights']['mano_shape']:g} | {cfg['reg_shape']:g} | "
            f"{slope(best['betas'], gt['betas']):.3f} | {slope(best['hand_pose'], gt['hand_pose']):.3f} | "
            f"{err.mean():.2f} | {rel.mean():.2f} | {vert:.2f} | {time.perf_counter() - start:.0f} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
