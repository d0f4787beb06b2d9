"""Thin Hydra entry of ``python -m ev2hands.predict`` (config ``conf/predict.yaml``)."""

from __future__ import annotations

from typing import Any

import hydra
from omegaconf import DictConfig, OmegaConf

from ev2hands.paths import CONF_DIR

__all__ = ["main", "run"]


def run(cfg: DictConfig) -> Any:
    """Track ``cfg.input`` with ``cfg.ckpt_path`` into ``cfg.output_dir``; prints and returns the outputs."""
    from .api import track_recording

    c: dict[str, Any] = OmegaConf.to_container(cfg, resolve=True)  # type: ignore[assignment]
    if c.get("threads"):
        import torch

        torch.set_num_threads(int(c["threads"]))
    win, out = c["window"], c["outputs"]
    camera = {k: v for k, v in (c.get("camera") or {}).items() if k != "name" and v is not None}
    result = track_recording(
        c["input"],
        c["ckpt_path"],
        c["output_dir"],
        camera=camera or None,
        table=out["table"],
        meshes=out["meshes"],
        mesh_every=out["mesh_every"],
        video=out["video"],
        video_fps=out["video_fps"],
        playback_rate=out["playback_rate"],
        max_video_frames=out["max_video_frames"],
        progress=c["progress"],
        chunk_events=c["read"]["chunk_events"],
        read_options=c["read"]["options"],
        dense_table=bool(out.get("dense_table", False)),
        tracker_options={
            "window_us": win["window_us"],
            "stride_us": win["stride_us"],
            "min_events": win["min_events"],
            "min_valid_events": win["min_valid_events"],
            "max_span_us": win["max_span_us"],
            "max_event_age_us": win["max_event_age_us"],
            "batch_size": win["batch_size"],
            "gap_min_steps": win.get("gap_min_steps", 1000),
            "presence_on": c["presence"]["on_threshold"],
            "presence_off": c["presence"]["off_threshold"],
            "smoothing": c["smoothing"],
            "seed": c["seed"],
            "map_location": c["device"],
        },
    )
    print(result.summary(), flush=True)
    return result


@hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="predict")
def main(cfg: DictConfig) -> None:
    """Track a recording (see ``docs/tracking.md``); a user error prints one line (exit status 2)."""
    from ev2hands._cli import report_user_errors

    report_user_errors("ev2hands.predict", run, cfg)
