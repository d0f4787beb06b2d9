"""Benchmark: paper-size Ev2HandsNet inference (eval, no_grad) — optimised path vs the straightforward one.

Times ``Ev2HandsNet()`` (paper size, EC input, N = 2048 points) at B = 1 and B = 16 on ``--threads`` torch
threads (default 2), side by side **in the same process and with the same weights** with
``ev2hands.model.reference.reference_forward`` (Python-loop FPS, sort-based ball query, full-sort 3-NN,
Conv2d MLPs on (B, C, K, S) grouped tensors, separate batch-norm). Runs alternate between the two so load
changes hit both. Prints ms/sample, GFLOP/sample (counted with ``torch.utils.flop_counter`` on both paths:
the reference's count is the architecture's, the optimised path executes fewer), the achieved GFLOP/s
(architecture FLOPs / time, and executed FLOPs / time), the machine's measured fp32 GEMM peak on the same
threads, the speed-up and the largest output difference.

bf16: CPU autocast when the CPU has bf16 units (``avx512_bf16`` / ``amx_bf16`` flags), CUDA autocast with
``--device cuda``: speed and output change. ``--ckpt PATH --data ROOT`` also reports the MPJPE change on
``ROOT``'s test split (needs ``ev2hands.training.checkpoint.load_network``).

The optimised path's CPU point ops are the numba kernels by default; ``--point-ops torch`` times the
pure-torch ops instead (the ones CUDA runs; same indices). Each path's page faults and kernel CPU time are
printed too: the reference's large temporaries are fresh ``mmap`` pages every call, so a good part of its
time can be the kernel zeroing pages (run it under ``MALLOC_MMAP_MAX_=0 MALLOC_TRIM_THRESHOLD_=68719476736``
for a reference whose allocations are reused).

Run: ``.venv/bin/python benchmarks/bench_model.py [--repeats 3] [--batches 1 16] [--device cuda]``.
"""

from __future__ import annotations

import argparse
import resource
import statistics
import time
from collections.abc import Callable
from typing import Any

import torch
from torch.utils.flop_counter import FlopCounterMode

from _machine import cpu_model, load_average  # same folder (run as a script)
from ev2hands.model import Ev2HandsNet, pointnet2
from ev2hands.model.reference import reference_forward

COMPARE_KEYS = ("seg_logits", "global_orient", "hand_pose", "betas", "transl", "presence_logit", "joints")


def cpu_flags() -> set[str]:
    try:
        with open("/proc/cpuinfo") as handle:
            for line in handle:
                if line.startswith("flags"):
                    return set(line.split(":", 1)[1].split())
    except OSError:
        pass
    return set()


def cpu_has_bf16() -> bool:
    flags = cpu_flags()
    return bool({"avx512_bf16", "amx_bf16"} & flags)


def sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize()


def timed(fn: Callable[[], Any], device: torch.device) -> float:
    sync(device)
    start = time.perf_counter()
    fn()
    sync(device)
    return time.perf_counter() - start


class KernelTime:
    """Page faults and kernel (system) CPU time of the calls made inside ``with`` blocks, summed."""

    def __init__(self) -> None:
        self.faults = 0
        self.system_s = 0.0
        self.calls = 0

    def __enter__(self) -> KernelTime:
        self._start = resource.getrusage(resource.RUSAGE_SELF)
        return self

    def __exit__(self, *exc: object) -> None:
        end = resource.getrusage(resource.RUSAGE_SELF)
        self.faults += end.ru_minflt - self._start.ru_minflt
        self.system_s += end.ru_stime - self._start.ru_stime
        self.calls += 1

    def line(self, batch: int, wall_s: float) -> str:
        calls = max(self.calls, 1)
        system = self.system_s / calls / batch
        return (
            f"{self.faults / calls / batch:,.0f} page faults/sample, kernel CPU time "
            f"{system * 1e3:.0f} ms/sample ({system / wall_s:.0%} of the wall time)"
        )


def gemm_peak(dtype: torch.dtype, device: torch.device, size: int = 2048, repeats: int = 10) -> float:
    """Best-of-``repeats`` GFLOP/s of one ``size³`` matrix product."""
    a = torch.randn(size, size, device=device).to(dtype)
    b = torch.randn(size, size, device=device).to(dtype)
    for _ in range(3):
        a @ b
    best = min(timed(lambda: a @ b, device) for _ in range(repeats))
    return 2 * size**3 / best / 1e9


def count_flops(fn: Callable[[], Any]) -> float:
    counter = FlopCounterMode(display=False)
    with counter:
        fn()
    return float(counter.get_total_flops())


def make_points(batch: int, num: int, device: torch.device, seed: int = 0) -> torch.Tensor:
    """An EC-like cloud: x', y', t' uniform in [-1, 1]³ (t' on a thin slab), counts 0..2."""
    gen = torch.Generator().manual_seed(seed)
    xyz = torch.rand(batch, num, 3, generator=gen) * 2 - 1
    xyz[..., 2] *= 0.5
    counts = torch.randint(0, 3, (batch, num, 2), generator=gen).float()
    return torch.cat([xyz, counts], -1).to(device)


def randomize_bn(net: torch.nn.Module, seed: int = 0) -> None:
    """Non-trivial BN statistics (an untrained net has mean 0 / var 1), so folding is really exercised."""
    gen = torch.Generator().manual_seed(seed)
    for m in net.modules():
        if isinstance(m, torch.nn.BatchNorm1d):
            n = m.num_features
            m.running_mean.copy_(torch.rand(n, generator=gen) * 0.2 - 0.1)
            m.running_var.copy_(torch.rand(n, generator=gen) * 1.5 + 0.5)
            m.weight.data.copy_(torch.rand(n, generator=gen) + 0.5)
            m.bias.data.copy_(torch.rand(n, generator=gen) * 0.2 - 0.1)
    for reg in getattr(net, "regressors", []):
        torch.nn.init.normal_(reg.head.last.weight, std=0.3 / reg.head.last.in_features**0.5, generator=gen)


def max_diff(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> tuple[str, float]:
    diffs = {k: (a[k].float() - b[k].float()).abs().max().item() for k in COMPARE_KEYS if k in a}
    key = max(diffs, key=lambda k: diffs[k])
    return key, diffs[key]


def bench_cpu(args: argparse.Namespace) -> None:
    device = torch.device("cpu")
    peak = gemm_peak(torch.float32, device)
    has_bf16 = cpu_has_bf16()
    print(f"fp32 GEMM peak (2048³, {args.threads} threads): {peak:.0f} GFLOP/s")
    if has_bf16:
        print(
            f"bf16 GEMM peak (2048³, {args.threads} threads): {gemm_peak(torch.bfloat16, device):.0f} GFLOP/s"
        )
    torch.manual_seed(0)
    net = Ev2HandsNet().eval()
    randomize_bn(net)
    for batch in args.batches:
        points = make_points(batch, args.points, device)
        with torch.no_grad():
            arch_flops = count_flops(lambda p=points: reference_forward(net, p)) / batch
            exec_flops = count_flops(lambda p=points: net(p)) / batch
            fast_out, ref_out = net(points), reference_forward(net, points)  # warm-up + outputs
            key, diff = max_diff(fast_out, ref_out)
            fast_t, ref_t, bf16_t = [], [], []
            fast_kernel, ref_kernel = KernelTime(), KernelTime()
            ref_repeats = args.ref_repeats if args.ref_repeats else (args.repeats if batch == 1 else 1)
            for i in range(args.repeats):
                with fast_kernel:
                    fast_t.append(timed(lambda p=points: net(p), device) / batch)
                if i < ref_repeats:
                    with ref_kernel:
                        ref_t.append(timed(lambda p=points: reference_forward(net, p), device) / batch)
                if has_bf16:
                    with torch.autocast("cpu", dtype=torch.bfloat16):
                        if i == 0:
                            bf16_out = net(points)
                        bf16_t.append(timed(lambda p=points: net(p), device) / batch)
        fast, ref = statistics.median(fast_t), statistics.median(ref_t)
        print(
            f"\nB={batch:<3d} N={args.points}  load {load_average()}\n"
            f"  GFLOP/sample: architecture {arch_flops / 1e9:.2f} (reference executes this), "
            f"optimised path executes {exec_flops / 1e9:.2f}\n"
            f"  reference  {ref * 1e3:8.1f} ms/sample  {arch_flops / ref / 1e9:6.1f} GFLOP/s  "
            f"(median of {len(ref_t)})\n"
            f"  optimised  {fast * 1e3:8.1f} ms/sample  {arch_flops / fast / 1e9:6.1f} GFLOP/s architecture, "
            f"{exec_flops / fast / 1e9:6.1f} executed  (median of {len(fast_t)})\n"
            f"  speed-up {ref / fast:.2f}x;  at the GEMM peak: {arch_flops / peak / 1e6:.1f} ms/sample "
            f"(architecture), {exec_flops / peak / 1e6:.1f} ms/sample (executed)\n"
            f"  max |optimised − reference| = {diff:.2e} ({key})\n"
            f"  reference: {ref_kernel.line(batch, ref)}\n"
            f"  optimised: {fast_kernel.line(batch, fast)}"
        )
        if has_bf16:
            bf = statistics.median(bf16_t)
            jd = (bf16_out["joints"] - fast_out["joints"]).norm(dim=-1)
            print(
                f"  bf16 autocast {bf * 1e3:8.1f} ms/sample ({fast / bf:.2f}x fp32 optimised, "
                f"{ref / bf:.2f}x reference); joints vs fp32: mean {jd.mean() * 1e3:.3f} mm, "
                f"max {jd.max() * 1e3:.3f} mm"
            )
    if not has_bf16:
        print("bf16: this CPU has no avx512_bf16 / amx_bf16: skipped")


def bench_cuda(args: argparse.Namespace) -> None:
    device = torch.device("cuda")
    print(f"GPU: {torch.cuda.get_device_name()}")
    print(f"fp32 GEMM peak: {gemm_peak(torch.float32, device, 4096):.0f} GFLOP/s (TF32 off)")
    print(f"bf16 GEMM peak: {gemm_peak(torch.bfloat16, device, 4096):.0f} GFLOP/s")
    torch.manual_seed(0)
    net = Ev2HandsNet().eval().to(device)
    randomize_bn(net)
    for batch in args.batches:
        points = make_points(batch, args.points, device)
        with torch.no_grad():
            out = net(points)
            t32 = statistics.median(timed(lambda p=points: net(p), device) for _ in range(args.repeats))
            with torch.autocast("cuda", dtype=torch.bfloat16):
                out16 = net(points)
                t16 = statistics.median(timed(lambda p=points: net(p), device) for _ in range(args.repeats))
        jd = (out16["joints"] - out["joints"]).norm(dim=-1)
        print(
            f"B={batch:<4d} fp32 {t32 / batch * 1e3:7.2f} ms/sample ({batch / t32:7.0f} windows/s)   "
            f"bf16 {t16 / batch * 1e3:7.2f} ms/sample ({batch / t16:7.0f} windows/s), joints vs fp32 "
            f"mean {jd.mean() * 1e3:.3f} mm"
        )


def mpjpe_change(args: argparse.Namespace) -> None:
    """Root-relative MPJPE of a checkpoint on a test split, fp32 vs bf16 autocast."""
    try:
        from ev2hands.training.checkpoint import load_network  # written with the trainer
    except ImportError as exc:
        print(f"--ckpt: ev2hands.training.checkpoint.load_network is not available ({exc}); skipped")
        return
    from torch.utils.data import DataLoader

    from ev2hands.data.collate import collate_event_batch
    from ev2hands.data.datamodules import evenly_spaced_subset
    from ev2hands.data.synthetic import SyntheticEventsDataset

    device = torch.device(args.device)
    loaded = load_network(args.ckpt)
    net = loaded.net.to(device).eval()
    representation = dict(loaded.representation)
    rep = str(representation.get("name", "ec"))
    dataset = SyntheticEventsDataset(
        args.data, "test", representation=rep, num_points=int(representation.get("num_points", 2048)),
        counts=str(representation.get("counts", "raw")), show_progress=False,
    )  # fmt: skip
    subset = evenly_spaced_subset(dataset, args.max_windows)  # windows spread over the whole split
    n = len(subset)  # type: ignore[arg-type]
    loader = DataLoader(subset, batch_size=32, collate_fn=collate_event_batch)
    amp_dtype = torch.bfloat16
    can_bf16 = device.type == "cuda" or cpu_has_bf16()
    errs: dict[str, list[torch.Tensor]] = {"fp32": [], "bf16": []}
    diffs = []
    with torch.no_grad():
        for batch in loader:
            x = batch["events"].to(device)
            gt, present = batch["joints"].to(device), batch["present"].to(device)
            gt_rel = gt - gt[:, :, :1]
            preds = {"fp32": net(x)["joints"]}
            if can_bf16:
                with torch.autocast(device.type, dtype=amp_dtype):
                    preds["bf16"] = net(x)["joints"].float()
                diffs.append((preds["bf16"] - preds["fp32"]).norm(dim=-1)[present])
            for name, p in preds.items():
                errs[name].append(((p - p[:, :, :1]) - gt_rel).norm(dim=-1)[present])
    res = {k: torch.cat(v).mean().item() * 1e3 for k, v in errs.items() if v}
    print(f"\n{args.ckpt} on {args.data} test ({n} windows, {rep}):")
    for k, v in res.items():
        print(f"  root-relative MPJPE {k}: {v:.2f} mm")
    if diffs:
        print(
            f"  MPJPE change bf16 − fp32: {res['bf16'] - res['fp32']:+.3f} mm; mean joint shift "
            f"{torch.cat(diffs).mean().item() * 1e3:.3f} mm"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument(
        "--ref-repeats", type=int, default=0, help="reference repeats (default: 3 at B=1, else 1)"
    )
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 16])
    parser.add_argument("--points", type=int, default=2048)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--device", default="cpu", choices=["cpu", "cuda"])
    parser.add_argument("--ckpt", default=None, help="checkpoint for the MPJPE check")
    parser.add_argument("--data", default=None, help="synthetic dataset root for the MPJPE check")
    parser.add_argument("--max-windows", type=int, default=2048)
    parser.add_argument(
        "--point-ops",
        default="numba",
        choices=["numba", "torch"],
        help="CPU FPS / ball query / 3-NN of the optimised path: numba kernels (default) or pure torch",
    )
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    pointnet2.NUMBA_POINT_OPS = args.point_ops == "numba"
    print(
        f"CPU: {cpu_model()}  load {load_average()}  torch {torch.__version__}  threads {args.threads}  "
        f"capability {torch.backends.cpu.get_cpu_capability()}  bf16 units: {cpu_has_bf16()}  "
        f"point ops: {args.point_ops}"
    )
    if args.device == "cuda":
        if not torch.cuda.is_available():
            raise SystemExit("--device cuda: no CUDA device visible")
        torch.backends.cuda.matmul.allow_tf32 = False
        bench_cuda(args)
    else:
        bench_cpu(args)
    if args.ckpt and args.data:
        mpjpe_change(args)
    print(f"\nload at the end {load_average()}")


if __name__ == "__main__":
    main()
