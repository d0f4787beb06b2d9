"""Baseline check of the training recipe: a plain PointNet trained for ``--minutes`` on the demo's windows.

A plain PointNet (shared per-point MLP 5→64→128→256 with batch norm, max-pool, MLP 256→256→126) regresses
the root-relative joints of both hands only (no segmentation, no attention, no MANO, no absolute position),
with a per-joint Euclidean loss in mm on the present hands. Like the quickstart's output prior, its output
starts at the training split's mean root-relative pose (it learns the residual). It trains on the windows
the quickstart trains on (``+experiment=quickstart``: 2,048-event count windows with stride 512, 1,024-point
event clouds, batch 16, the train split without augmentation) for a fixed wall-clock budget, then is
tested on the test split.

The quickstart must beat it: R-AUC is root-relative, so the plain network competes on exactly the metric
it is trained for. RR-AUC needs each hand's position relative to the right wrist, which this network does
not predict: it places its hands at the training split's mean wrists (as the mean-pose baseline does), so
its RR-AUC is printed for reference only.

Prints the processor, the threads, the steps and samples/s, then test R-AUC / RR-AUC / MPJPE of the
plain PointNet, of the mean-pose baseline and, with ``--compare RUN/metrics.json`` (the demo's
``demo_output/quickstart/metrics.json``), of the quickstart model.

Run: ``.venv/bin/python benchmarks/bench_plain_pointnet.py --data data/synthetic/demo --minutes 10
--compare demo_output/quickstart/metrics.json [--out plain_pointnet.json]``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from _machine import cpu_model, load_average  # same folder (run as a script)
from ev2hands.data import SyntheticEventsDataModule
from ev2hands.metrics import pose_metrics
from ev2hands.training.prior import compute_prior, mean_pose_metrics

NUM_JOINTS = 21


class PlainPointNet(nn.Module):
    """Shared MLP + max-pool: ``(B,N,C)`` clouds → root-relative joints ``(B,2,21,3)`` m [left, right]."""

    def __init__(self, in_channels: int = 5, width: int = 256, mean_joints: np.ndarray | None = None) -> None:
        super().__init__()
        mean = torch.zeros(2, NUM_JOINTS, 3) if mean_joints is None else torch.as_tensor(mean_joints).float()
        self.register_buffer("mean_rel", root_relative(mean[None])[0])  # the output starts at the mean pose
        self.point_mlp = nn.Sequential(
            nn.Conv1d(in_channels, 64, 1), nn.BatchNorm1d(64), nn.ReLU(),
            nn.Conv1d(64, 128, 1), nn.BatchNorm1d(128), nn.ReLU(),
            nn.Conv1d(128, width, 1), nn.BatchNorm1d(width), nn.ReLU(),
        )  # fmt: skip
        self.head = nn.Sequential(
            nn.Linear(width, 256), nn.BatchNorm1d(256), nn.ReLU(), nn.Linear(256, 2 * NUM_JOINTS * 3)
        )

    def forward(self, points: Tensor) -> Tensor:
        features = self.point_mlp(points.transpose(1, 2)).amax(dim=2)  # (B, width)
        joints = self.mean_rel + self.head(features).view(-1, 2, NUM_JOINTS, 3) * 0.01
        return root_relative(joints)


def root_relative(joints: Tensor) -> Tensor:
    """``(B,2,21,3)`` → each hand minus its own wrist."""
    return joints - joints[:, :, :1]


def masked_joint_loss_mm(pred_rel: Tensor, gt_joints: Tensor, present: Tensor) -> Tensor:
    """Mean per-joint Euclidean distance in mm over the present hands (0 when none is present)."""
    dist = (pred_rel - root_relative(gt_joints)).norm(dim=-1).mean(dim=-1) * 1000.0  # (B,2)
    mask = present.float()
    return (dist * mask).sum() / mask.sum().clamp(min=1.0)


def make_datamodule(root: Path, batch_size: int, seed: int) -> SyntheticEventsDataModule:
    """The quickstart's windows (conf/experiment/quickstart.yaml): count windows, 1,024-point EC clouds."""
    return SyntheticEventsDataModule(
        root, batch_size=batch_size, representation="ec", window="count", count=2048, count_stride=512,
        num_points=1024, seed=seed, eval_batch_size=64,
    )  # fmt: skip


def train(net: PlainPointNet, datamodule: SyntheticEventsDataModule, seconds: float, lr: float) -> dict:
    """Adam on the masked joint loss until ``seconds`` of wall clock have passed; returns step counts."""
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    net.train()
    steps = samples = 0
    start = time.perf_counter()
    epoch = 0
    while time.perf_counter() - start < seconds:
        loader = datamodule.train_dataloader()
        sampler = getattr(loader, "sampler", None)
        if hasattr(sampler, "set_epoch"):
            sampler.set_epoch(epoch)
        for batch in loader:
            if len(batch["present"]) < 2:
                continue
            loss = masked_joint_loss_mm(net(batch["events"]), batch["joints"], batch["present"])
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            steps += 1
            samples += len(batch["present"])
            if steps % 200 == 0:
                print(f"  step {steps}: loss {loss.item():.1f} mm, {time.perf_counter() - start:.0f} s")
            if time.perf_counter() - start >= seconds:
                break
        epoch += 1
    elapsed = time.perf_counter() - start
    return {"steps": steps, "samples": samples, "seconds": elapsed, "samples_per_s": samples / elapsed}


@torch.no_grad()
def test(net: PlainPointNet, datamodule: SyntheticEventsDataModule, mean_joints: np.ndarray) -> dict:
    """Test-split pose metrics; hands placed at the mean wrists ``mean_joints[:, 0]`` (metres)."""
    net.eval()
    datamodule.setup("test")
    preds, gts, present = [], [], []
    for batch in datamodule.test_dataloader():
        rel = net(batch["events"]).double().numpy()
        preds.append(rel + mean_joints[None, :, :1].astype(np.float64))
        gts.append(batch["joints"].double().numpy())
        present.append(batch["present"].numpy())
    pred, gt, mask = np.concatenate(preds), np.concatenate(gts), np.concatenate(present)
    return {"model": pose_metrics(pred, gt, mask), "baseline": mean_pose_metrics(mean_joints, gt, mask)}


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, default=Path("data/synthetic/demo"))
    parser.add_argument("--minutes", type=float, default=10.0, help="training wall-clock budget")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--lr", type=float, default=1e-3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--compare", type=Path, default=None, help="a run's metrics.json (the quickstart)")
    parser.add_argument("--out", type=Path, default=None, help="write the results as JSON")
    args = parser.parse_args(argv)

    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    print(f"CPU: {cpu_model()}, {args.threads} threads, load {load_average()}")
    datamodule = make_datamodule(args.data, args.batch, args.seed)
    datamodule.setup("fit")
    prior = compute_prior(datamodule)
    channels = int(datamodule.train_set[0]["events"].shape[-1])
    net = PlainPointNet(in_channels=channels, mean_joints=prior.mean_joints)
    print(f"plain PointNet: {sum(p.numel() for p in net.parameters()):,} parameters, {args.minutes} min")
    run = train(net, datamodule, args.minutes * 60.0, args.lr)
    print(f"trained {run['steps']} steps, {run['samples_per_s']:.1f} samples/s")
    metrics = test(net, datamodule, prior.mean_joints)
    result: dict[str, Any] = {"cpu": cpu_model(), "threads": args.threads, "minutes": args.minutes, **run}
    result.update(plain=metrics["model"], baseline=metrics["baseline"])
    rows = [("plain PointNet", metrics["model"]), ("mean pose", metrics["baseline"])]
    if args.compare is not None:
        ref = json.loads(args.compare.read_text())
        quick = {k: ref.get(f"test/{k}", float("nan")) for k in ("r_auc", "rr_auc", "mpjpe_mm")}
        result["quickstart"] = quick
        rows.insert(0, ("quickstart (--compare)", quick))
    print(f"{'test split':<24} {'R-AUC':>7} {'RR-AUC':>7} {'MPJPE mm':>9}")
    for name, values in rows:
        print(f"{name:<24} {values['r_auc']:7.3f} {values['rr_auc']:7.3f} {values['mpjpe_mm']:9.1f}")
    print("(the plain PointNet's RR-AUC uses the mean wrists: it predicts root-relative joints only)")
    if "quickstart" in result:
        beaten = result["quickstart"]["r_auc"] > metrics["model"]["r_auc"]
        print("quickstart R-AUC beats the plain PointNet" if beaten else "plain PointNet is NOT beaten")
    if args.out is not None:
        args.out.write_text(json.dumps(result, indent=2, default=float))
    return result


if __name__ == "__main__":
    main()
