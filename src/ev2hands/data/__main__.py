"""``python -m ev2hands.data data=synthetic|real representation=ec|raw|lnes data.root=DIR``.

Builds the configured DataModule (``conf/data_path.yaml``) and prints split sizes and batch layouts; any
error (missing, corrupt or inconsistent data, bad config) is printed and the exit status is 1.
"""

from __future__ import annotations

import sys

import hydra
from omegaconf import DictConfig

from ev2hands.paths import CONF_DIR


@hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="data_path")
def main(cfg: DictConfig) -> None:
    """Instantiate ``cfg.data`` and print what it serves."""
    from hydra.utils import instantiate

    from ev2hands.data.inspect import describe_datamodule

    try:
        datamodule = instantiate(cfg.data)
        summary = describe_datamodule(datamodule, num_batches=int(cfg.num_batches))
    except Exception as exc:  # any failure (missing or corrupt data, bad config) → message and exit status 1
        cause = exc.__cause__ if type(exc).__name__ == "InstantiationException" and exc.__cause__ else exc
        print(f"error: {type(cause).__name__}: {cause}", file=sys.stderr)
        raise SystemExit(1) from exc
    print(f"{type(datamodule).__name__} at {cfg.data.root} (representation={cfg.representation.name})")
    for split, size in summary["splits"].items():
        print(f"  {split:<5} {size:,} windows")
    for index, layout in enumerate(summary["batches"]):
        print(f"  batch {index}:")
        for key, text in layout.items():
            print(f"    {key:<16} {text}")


if __name__ == "__main__":
    main()
