"""``python -m ev2hands.evaluate ckpt_path=CKPT [data=...] [output_dir=DIR]``: re-test a checkpoint.

Thin Hydra entry over :func:`ev2hands.training.evaluate` (config ``conf/eval.yaml``); writes
``metrics.json``, ``test_predictions.npz`` and ``pck_curves.png`` like a training run.
"""

from __future__ import annotations

import json

import hydra
from omegaconf import DictConfig

from ev2hands.paths import CONF_DIR


@hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="eval")
def main(cfg: DictConfig) -> None:
    """Test the checkpoint and print the metrics."""
    from ev2hands._cli import report_user_errors
    from ev2hands.training.run import evaluate

    metrics = report_user_errors("ev2hands.evaluate", evaluate, cfg)
    shown = {k: v for k, v in metrics.items() if k.startswith("test/") or k == "output_dir"}
    print(json.dumps(shown, indent=2))


if __name__ == "__main__":
    main()
