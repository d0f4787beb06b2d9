"""Does a checkpoint see hands from above? Presence and segmentation on standard and top-down synthetic views.

Run: ``.venv/bin/python benchmarks/bench_views.py [--ckpt CKPT] [--keep DIR] [--threads 1]``.

Generates two small test sets with the same seed, subjects and pose prior (``size=tiny`` with the scene
variety on, 16 test clips, half of them with one hand, no hand-free clips):

* ``standard``: the default views (35 % of the clips non-frontal: tilt −20…50°, roll ±20°, distance
  0.9–1.6×);
* ``top-down``: every clip seen from above and farther, at any roll (tilt 60…90°, roll ±180°, distance
  1.6–2.6×): the view of the shared EDAT24 recording (a hand over a workbench, the forearm from the top of
  the image).

For every test window (2,048-event windows every 512 events, as the shipped model's training) it runs the
network and reports, per set and per kind of window (both hands, one hand): the median share of the
window's points the segmentation calls background, the median presence probability of the hands that are
there, and the share of those hands at or above the checkpoint's presence threshold (its calibrated per-hand
threshold, else its ``presence_threshold``). A network that learned hands, not the training views, scores
alike on both sets.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from _machine import cpu_model

VIEWS = {
    "standard": [],
    "top-down": [
        "variety.view_probability=1.0",
        "variety.view_tilt_deg=[60.0,90.0]",
        "variety.view_roll_deg=[-180.0,180.0]",
        "variety.distance_scale=[1.6,2.6]",
    ],
}
COMMON = [
    "size=tiny", "seed=11", "variety.enabled=true", "variety.single_hand_probability=0.5",
    "variety.hand_free_probability=0.0", "size.splits.test.num_sequences=16",
    "size.splits.test.num_subjects=4", "size.sequences_per_shard=16",
]  # fmt: skip


def generate(root: Path, overrides: list[str]) -> None:
    if (root / "manifest.json").is_file():
        return
    cmd = [sys.executable, "-m", "ev2hands.generate", *COMMON, *overrides, f"output_dir={root}",
           f"hydra.run.dir={root}_hydra"]  # fmt: skip
    done = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"generating {root} failed:\n{done.stderr[-2000:]}")


def thresholds(hparams: dict) -> np.ndarray:
    from ev2hands.predict.presence import calibration_from_hparams

    calibration = calibration_from_hparams(hparams, "checkpoint")
    if calibration is None:
        return np.full(2, float(hparams.get("presence_threshold", 0.5)))
    return np.broadcast_to(np.asarray(calibration.thresholds, dtype=np.float64), 2)


def measure(ckpt: str, root: Path) -> list[dict]:
    import torch

    from ev2hands.data.collate import collate_event_batch
    from ev2hands.data.synthetic import SyntheticEventsDataset
    from ev2hands.training.checkpoint import load_network

    loaded = load_network(ckpt)
    rep = loaded.representation
    ds = SyntheticEventsDataset(
        root, "test", show_progress=False, window="count", count=2048, count_stride=512,
        num_points=int(rep.get("num_points", 2048)), counts=str(rep.get("counts", "raw")),
    )  # fmt: skip
    background, prob, present = [], [], []
    with torch.inference_mode():
        for batch in torch.utils.data.DataLoader(ds, batch_size=64, collate_fn=collate_event_batch):
            out = loaded.net(batch["events"])
            background.append((out["seg_logits"].argmax(-1) == 0).float().mean(1).numpy())
            prob.append(torch.sigmoid(out["presence_logit"]).numpy())
            present.append(batch["present"].numpy())
    bg, p, pres = np.concatenate(background), np.concatenate(prob), np.concatenate(present)
    theta = thresholds(loaded.hparams)
    rows = []
    for kind, mask in (("both hands", pres.all(1)), ("one hand", pres.any(1) & ~pres.all(1))):
        hand_p = p[mask][pres[mask]]
        above = (p[mask] >= theta)[pres[mask]]
        rows.append({
            "kind": kind, "windows": int(mask.sum()), "background": float(np.median(bg[mask])),
            "presence": float(np.median(hand_p)), "found": float(above.mean()),
        })  # fmt: skip
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    parser.add_argument("--ckpt", default=None, help="checkpoint (default: the shipped pretrained model)")
    parser.add_argument("--keep", default=None, help="folder for the two generated sets (reused if there)")
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    import torch

    torch.set_num_threads(args.threads)
    os.environ.setdefault("OMP_NUM_THREADS", str(args.threads))
    from ev2hands.pretrained import checkpoint_label

    ckpt = args.ckpt
    if ckpt is None:
        from ev2hands import pretrained_checkpoint

        ckpt = str(pretrained_checkpoint())
    print(f"CPU: {cpu_model()}; network: {checkpoint_label(ckpt)}")
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(args.keep) if args.keep else Path(tmp)
        print("| views | windows | kind | background share (median) | presence p (median) | hands found |")
        print("|---|---|---|---|---|---|")
        for name, overrides in VIEWS.items():
            root = base / name.replace("-", "_")
            generate(root, overrides)
            for row in measure(ckpt, root):
                print(f"| {name} | {row['windows']} | {row['kind']} | {row['background']:.2f} | "
                      f"{row['presence']:.3f} | {100 * row['found']:.0f} % |", flush=True)  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
