"""``python -m ev2hands.calibrate_presence data.root=DIR [ckpt_path=CKPT] [rule=...] [write_checkpoint=F]``.

Runs a checkpoint (no ``ckpt_path``: the shipped model) on a dataset's validation windows, picks each hand's
presence threshold (:func:`ev2hands.predict.presence.calibrate_presence`), prints them and writes
``presence_calibration.json`` to ``output_dir``; ``write_checkpoint=PATH`` also writes a copy of the
checkpoint whose ``hyper_parameters.presence_calibration`` the tracker (``python -m ev2hands.predict``)
reads. Config ``conf/calibrate_presence.yaml`` (the data set up as ``ev2hands.evaluate`` does).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import hydra
import numpy as np
from omegaconf import DictConfig, open_dict

from ev2hands.paths import CONF_DIR

#: Output folder when ``output_dir`` is not given.
DEFAULT_OUTPUT_DIR = "calibrate_presence"
#: File written to ``output_dir``.
OUTPUT_FILE = "presence_calibration.json"


def split_presence_logits(module: Any, datamodule: Any, split: str) -> tuple[np.ndarray, np.ndarray]:
    """``(logits (N,2), present (N,2) bool)`` of ``split`` (val | test) through ``module.net`` (eval mode)."""
    import torch

    if split not in ("val", "test"):
        raise ValueError(f"split must be val or test, got {split!r}")
    loader = datamodule.val_dataloader() if split == "val" else datamodule.test_dataloader()
    logits, present = [], []
    net = module.net.eval()
    with torch.inference_mode():
        for batch in loader:
            out = net(batch["events"])
            if "presence_logit" not in out:
                raise ValueError("the network has no presence head (no presence_logit): nothing to calibrate")
            logits.append(out["presence_logit"].float().cpu().numpy())
            present.append(batch["present"].bool().cpu().numpy())
    if not logits:
        raise ValueError(f"the dataset's {split} split has no windows: nothing to calibrate on")
    return np.concatenate(logits), np.concatenate(present)


def write_calibrated_checkpoint(source: Path, target: Path, calibration: dict[str, Any]) -> Path:
    """A copy of ``source`` (read weights-only, with every checkpoint check) with
    ``hyper_parameters.presence_calibration`` set, written atomically to ``target``."""
    import torch

    from ev2hands.predict.presence import HPARAM_KEY
    from ev2hands.training.checkpoint import read_checkpoint

    checkpoint = read_checkpoint(source)
    checkpoint["hyper_parameters"] = {**checkpoint["hyper_parameters"], HPARAM_KEY: calibration}
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp")
    try:
        torch.save(checkpoint, tmp)
        read_checkpoint(tmp)
        os.replace(tmp, target)
    finally:
        tmp.unlink(missing_ok=True)
    return target


def calibrate(cfg: DictConfig) -> dict[str, Any]:
    """Calibrate ``cfg.ckpt_path`` on ``cfg.data``'s ``cfg.split``; returns the calibration dict."""
    from ev2hands._atomic import atomic_write_bytes
    from ev2hands.predict.presence import calibrate_presence
    from ev2hands.pretrained import checkpoint_label
    from ev2hands.training.run import checkpoint_module_and_data

    ckpt = Path(str(cfg.ckpt_path))
    module, datamodule = checkpoint_module_and_data(cfg)
    logits, present = split_presence_logits(module, datamodule, str(cfg.split))
    result = calibrate_presence(
        logits, present, rule=str(cfg.rule), max_false_positive_rate=float(cfg.max_false_positive_rate),
        hysteresis_logit=float(cfg.hysteresis_logit),
        min_balanced_accuracy=float(cfg.min_balanced_accuracy),
        source={"checkpoint": checkpoint_label(ckpt), "data_root": str(cfg.data.get("root")),
                "split": str(cfg.split), "num_windows": len(logits)},
    )  # fmt: skip
    print(result.describe(), flush=True)
    out_dir = Path(cfg.output_dir or DEFAULT_OUTPUT_DIR)
    out_dir.mkdir(parents=True, exist_ok=True)
    data = result.to_dict()
    atomic_write_bytes(out_dir / OUTPUT_FILE, (json.dumps(data, indent=1) + "\n").encode())
    print(f"wrote {out_dir / OUTPUT_FILE}", flush=True)
    if cfg.get("write_checkpoint"):
        path = write_calibrated_checkpoint(ckpt, Path(str(cfg.write_checkpoint)), data)
        print(f"wrote {path} (hyper_parameters.presence_calibration; the tracker uses it)", flush=True)
    return data


@hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="calibrate_presence")
def main(cfg: DictConfig) -> None:
    """Calibrate and print; a user error prints one line (exit status 2)."""
    from ev2hands._cli import report_user_errors
    from ev2hands.evaluate import resolve_model

    with open_dict(cfg):
        explicit_output = cfg.get("output_dir")
    print(report_user_errors("ev2hands.calibrate_presence", resolve_model, cfg), flush=True)
    with open_dict(cfg):
        cfg.output_dir = explicit_output  # resolve_model's eval_pretrained default is evaluate's, not ours
    report_user_errors("ev2hands.calibrate_presence", calibrate, cfg)


if __name__ == "__main__":
    main()
