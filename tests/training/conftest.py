"""Composed training configs on tiny synthetic shards and Ev2Hands-R pickles (compose API, tmp run dirs)."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, open_dict

from ev2hands.paths import CONF_DIR
from tests.data.conftest import ShardSpec, make_real_pickle, write_dataset

#: Overrides that keep every test run small and quiet.
FAST = [
    "trainer=cpu",
    "logger=none",
    "data.num_workers=0",
    "data.batch_size=2",
    "representation.num_points=128",
    "trainer.enable_progress_bar=false",
    "trainer.enable_model_summary=false",
    "prior_samples=16",
]


@pytest.fixture(scope="session")
def train_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Tiny synthetic dataset: train (2 shards), val, test; realistic hand parameters are not needed."""
    root = tmp_path_factory.mktemp("train_synthetic")
    return write_dataset(root, {
        "train": [ShardSpec(seed=1, duration_us=8000), ShardSpec(seed=2, num_sequences=1, duration_us=8000)],
        "val": [ShardSpec(seed=3, duration_us=6000)],
        "test": [ShardSpec(seed=4, duration_us=6000)],
    })  # fmt: skip


@pytest.fixture(scope="session")
def real_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Ev2Hands-R-format folder with subjects 1-5 (pickles in the real layout)."""
    root = tmp_path_factory.mktemp("train_real")
    for subject in range(1, 6):
        make_real_pickle(root / f"subject_{subject}_event.pickle", seed=20 + subject, num_frames=6)
    return root


@pytest.fixture
def compose_train(tmp_path: Path) -> Iterator[Callable[..., DictConfig]]:
    """``compose_train(*overrides, config="train", output=None, fast=True)`` → a config with Hydra's
    runtime output dir set to ``output`` (default: ``tmp_path / "run"``)."""

    def _compose(
        *overrides: str, config: str = "train", output: Path | None = None, fast: bool = True
    ) -> DictConfig:
        GlobalHydra.instance().clear()
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            cfg = compose(
                config_name=config, overrides=[*(FAST if fast else []), *overrides], return_hydra_config=True
            )
        run_dir = output or tmp_path / "run"
        run_dir.mkdir(parents=True, exist_ok=True)
        with open_dict(cfg):
            cfg.hydra.runtime.output_dir = str(run_dir)
            cfg.hydra.job.num = 0
        HydraConfig.instance().set_config(cfg)
        return cfg

    yield _compose
    GlobalHydra.instance().clear()
