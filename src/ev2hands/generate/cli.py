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
    check_config(container)
    summary = generate_dataset(container)  # type: ignore[arg-type]
    print(format_summary(summary), flush=True)
    return summary


#: Types of the top-level keys of conf/generate.yaml (checked before any work starts).
CONFIG_TYPES: dict[str, tuple[type, ...]] = {
    "seed": (int,),
    "shard": (int, type(None)),
    "stage": (str,),
    "overwrite": (bool,),
    "progress": (bool,),
    "time_scale": (int, float),
    "gt_rate_hz": (int,),
    "sequence_gap_us": (int,),
    "output_dir": (str,),
}
STAGES = ("all", "shards", "manifest", "plan")


def check_config(container: dict[str, Any]) -> None:
    """Reject wrongly typed or out-of-range top-level values with a message naming the key."""
    from ev2hands._cli import ConfigValueError, check_types

    check_types(container, CONFIG_TYPES)
    if container.get("stage") not in STAGES:
        raise ConfigValueError(f"stage={container.get('stage')!r}: expected one of {', '.join(STAGES)}")
    for key in ("time_scale", "gt_rate_hz"):
        if key in container and not container[key] > 0:
            raise ConfigValueError(f"{key}={container[key]!r}: expected a positive number")
    if container.get("seed") is not None and container["seed"] < 0:
        raise ConfigValueError(f"seed={container['seed']}: expected an integer >= 0")


@hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="generate")
def main(cfg: DictConfig) -> None:
    """Generate the configured synthetic dataset (or one shard of it, or its manifest)."""
    from ev2hands._cli import report_user_errors

    report_user_errors("ev2hands.generate", run, cfg)


if __name__ == "__main__":
    main()
