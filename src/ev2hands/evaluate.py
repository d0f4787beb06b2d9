"""``python -m ev2hands.evaluate [ckpt_path=CKPT] [data=...] [data.root=DIR] [output_dir=DIR]``: re-test a
checkpoint (no ``ckpt_path``: the shipped pretrained model, ``ev2hands.pretrained_checkpoint()``).

Thin Hydra entry over :func:`ev2hands.training.evaluate` (config ``conf/eval.yaml``); writes
``metrics.json``, ``test_predictions.npz`` and ``pck_curves.png`` like a training run. Prints which model it
tests (path and short sha256) first. With the shipped model and no ``output_dir`` the files go to
``./eval_pretrained`` (never into the installed package).
"""

from __future__ import annotations

import json

import hydra
from omegaconf import DictConfig, open_dict

from ev2hands.paths import CONF_DIR

#: Output folder of the shipped model's evaluation when ``output_dir`` is not given.
PRETRAINED_OUTPUT_DIR = "eval_pretrained"


def resolve_model(cfg: DictConfig) -> str:
    """Fill ``cfg.ckpt_path`` (the shipped model when null; then ``output_dir`` defaults to
    :data:`PRETRAINED_OUTPUT_DIR`) and return the line naming the model."""
    from ev2hands.pretrained import checkpoint_label

    with open_dict(cfg):
        if cfg.get("ckpt_path") is None:
            from ev2hands.pretrained import pretrained_checkpoint

            cfg.ckpt_path = str(pretrained_checkpoint())
            if not cfg.get("output_dir"):
                cfg.output_dir = PRETRAINED_OUTPUT_DIR
    return f"model: {checkpoint_label(cfg.ckpt_path)}"


@hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="eval")
def main(cfg: DictConfig) -> None:
    """Test the checkpoint and print the metrics."""
    from ev2hands._cli import report_user_errors
    from ev2hands.training.run import evaluate

    print(report_user_errors("ev2hands.evaluate", resolve_model, cfg), flush=True)
    metrics = report_user_errors("ev2hands.evaluate", evaluate, cfg)
    shown = {k: v for k, v in metrics.items() if k.startswith("test/") or k == "output_dir"}
    print(json.dumps(shown, indent=2))


if __name__ == "__main__":
    main()
