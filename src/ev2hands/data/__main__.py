"""``python -m ev2hands.data data=synthetic|real representation=ec|raw|lnes data.root=DIR``.

Builds the configured DataModule (``conf/data_path.yaml``) and prints split sizes and batch layouts.
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

from ev2hands.paths import CONF_DIR


@hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="data_path")
def main(cfg: DictConfig) -> None:
    """Instantiate ``cfg.data`` and print what it serves."""
    from hydra.utils import instantiate

    from ev2hands.data.inspect import describe_datamodule

    datamodule = instantiate(cfg.data)
    summary = describe_datamodule(datamodule, num_batches=int(cfg.num_batches))
    print(f"{type(datamodule).__name__} at {cfg.data.root} (representation={cfg.representation.name})")
    for split, size in summary["splits"].items():
        print(f"  {split:<5} {size:,} windows")
    for index, layout in enumerate(summary["batches"]):
        print(f"  batch {index}:")
        for key, text in layout.items():
            print(f"    {key:<16} {text}")


if __name__ == "__main__":
    main()
