"""``python -m ev2hands [+experiment=NAME] [group=option ...] [key=value ...]``: train, validate, test.

Thin Hydra entry over :func:`ev2hands.training.train` (config ``conf/train.yaml``); see docs/training.md.
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

from ev2hands.paths import CONF_DIR


@hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="train")
def main(cfg: DictConfig) -> float | None:
    """Run one training job; returns ``cfg.optimized_metric`` for sweepers (Optuna, ...)."""
    from ev2hands._cli import report_user_errors
    from ev2hands.training.run import train

    metrics = report_user_errors("ev2hands", train, cfg)
    key = cfg.get("optimized_metric")
    value = metrics.get(key) if key else None
    return float(value) if isinstance(value, int | float) else None


if __name__ == "__main__":
    main()
