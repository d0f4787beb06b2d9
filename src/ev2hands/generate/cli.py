"""Thin Hydra entry of ``python -m ev2hands.generate`` (config ``conf/generate.yaml``)."""

from __future__ import annotations

import logging
from typing import Any

import hydra
from omegaconf import DictConfig, OmegaConf

from ev2hands.paths import CONF_DIR

__all__ = ["format_summary", "main", "run"]

log = logging.getLogger("ev2hands.generate")


def format_summary(summary: dict[str, Any]) -> str:
    """Human-readable final summary of a generation run."""
    lines = [
        f"output_dir: {summary['output_dir']} (stage={summary['stage']}, {summary['num_shards']} shards)"
    ]
    if "shards" in summary:
        lines += [
            f"  shard {s['index']:>4}  {s['file']}  {s['split']:<5}  {', '.join(s['actions'])}"
            for s in summary["shards"]
        ]
    if "generated" in summary:
        lines.append(
            f"generated {len(summary['generated'])} shard(s), skipped {len(summary['skipped'])} finished: "
            f"{summary['num_events']:,} events, {summary['simulated_s']:.2f} s simulated in "
            f"{summary['wall_s']:.1f} s "
            f"wall ({summary['events_per_s']:,.0f} events/s, "
            f"{summary['simulated_s_per_wall_s']:.3f} simulated s per wall s)"
        )
    if "manifest" in summary:
        lines.append(
            f"manifest: {summary['manifest']} ({summary['dataset_events']:,} events, "
            f"{summary['dataset_duration_s']:.2f} s in total)"
        )
    return "\n".join(lines)


def run(cfg: DictConfig) -> dict[str, Any]:
    """Resolve the config and run the configured stage; returns the summary dict."""
    from ev2hands.synth.dataset.dataset import generate_dataset

    container = OmegaConf.to_container(cfg, resolve=True)
    assert isinstance(container, dict)
    container.pop("hydra", None)
    summary = generate_dataset(container)  # type: ignore[arg-type]
    print(format_summary(summary), flush=True)
    return summary


@hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="generate")
def main(cfg: DictConfig) -> None:
    """Generate the configured synthetic dataset (or one shard of it, or its manifest)."""
    run(cfg)


if __name__ == "__main__":
    main()
