"""Benchmark: one training step (forward + backward + Adam step, joint L1 loss) of Ev2HandsNet.

Times the paper and ``small`` networks (EC input, N = 2048 points) at B = 16 in train mode on ``--threads``
torch threads (default 2), median of ``--repeats`` steps after warm-up, and prints samples/s and ms/sample
(the CPU demo's goal for ``small``: about 10 ms/sample). ``--device cuda`` times the same on the GPU (fp32
and bf16 autocast, default B = 128) and prints windows/s (goal there: ≥ 1,000 windows/s).

Run: ``.venv/bin/python benchmarks/bench_train_step.py [--sizes paper small] [--batch 16] [--device cuda]``.
"""

from __future__ import annotations

import argparse
import contextlib
import statistics
import time

import torch

from _machine import cpu_model, load_average  # same folder (run as a script)
from ev2hands.model import Ev2HandsNet


def make_batch(batch: int, num: int, device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    gen = torch.Generator().manual_seed(0)
    xyz = torch.rand(batch, num, 3, generator=gen) * 2 - 1
    counts = torch.randint(0, 3, (batch, num, 2), generator=gen).float()
    target = torch.randn(batch, 2, 21, 3, generator=gen) * 0.03 + torch.tensor([0.0, 0.0, 0.5])
    return torch.cat([xyz, counts], -1).to(device), target.to(device)


def step_time(size: str, batch: int, num: int, repeats: int, device: torch.device, amp: bool) -> float:
    torch.manual_seed(0)
    net = Ev2HandsNet(size=size).to(device).train()
    opt = torch.optim.Adam(net.parameters(), lr=1e-4)
    points, target = make_batch(batch, num, device)
    ctx = torch.autocast(device.type, dtype=torch.bfloat16) if amp else contextlib.nullcontext()

    def step() -> None:
        with ctx:
            out = net(points)
        loss = (out["joints"].float() - target).abs().mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    for _ in range(2):
        step()
    times = []
    for _ in range(repeats):
        if device.type == "cuda":
            torch.cuda.synchronize()
        start = time.perf_counter()
        step()
        if device.type == "cuda":
            torch.cuda.synchronize()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", nargs="+", default=["paper", "small"])
    parser.add_argument("--batch", type=int, default=None, help="default 16 on CPU, 128 on CUDA")
    parser.add_argument("--points", type=int, default=2048)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--device", default="cpu", choices=["cpu", "cuda"])
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    batch = args.batch or (128 if device.type == "cuda" else 16)
    where = torch.cuda.get_device_name() if device.type == "cuda" else f"{args.threads} threads"
    print(f"CPU: {cpu_model()}  load {load_average()}  torch {torch.__version__}  device: {where}")
    print(f"training step (fwd + bwd + Adam, joint L1), B={batch}, N={args.points}, train mode")
    for size in args.sizes:
        for amp in (False, True) if device.type == "cuda" else (False,):
            t = step_time(size, batch, args.points, args.repeats, device, amp)
            params = sum(p.numel() for p in Ev2HandsNet(size=size).parameters())
            print(
                f"  {size:6s} ({params / 1e6:.2f} M params){' bf16' if amp else ''}: {t * 1e3:8.1f} ms/step  "
                f"{t / batch * 1e3:7.2f} ms/sample  {batch / t:8.1f} samples/s   load {load_average()}"
            )


if __name__ == "__main__":
    main()
