"""Thin Hydra entry of ``python -m ev2hands.predict`` (config ``conf/predict.yaml``)."""

from __future__ import annotations

from typing import Any

import hydra
from omegaconf import DictConfig, OmegaConf

from ev2hands.paths import CONF_DIR

__all__ = ["input_overrides", "main", "recording_source", "run"]


def input_overrides(argv: list[str]) -> list[str]:
    """Command-line overrides with ``input=FILE`` read as ``input.path=FILE`` when ``input.<key>=`` is given.

    ``input`` is a node (``path``, ``flip_y``) that ``input=FILE`` replaces by the bare path; with a reader
    setting beside it (``input=FILE input.flip_y=true``, in any order) both must land in the node.
    """
    if not any(arg.startswith("input.") for arg in argv):
        return list(argv)
    return [f"input.path={arg[len('input=') :]}" if arg.startswith("input=") else arg for arg in argv]


def recording_source(value: Any) -> tuple[str, dict[str, Any]]:
    """``(path, reader options)`` of the ``input`` setting: a path, or ``{path, flip_y}``."""
    if isinstance(value, str):
        return value, {}
    if not isinstance(value, dict) or not isinstance(value.get("path"), str):
        raise ValueError(f"input: expected a recording path or {{path, flip_y}}, got {value!r}")
    return value["path"], ({"flip_y": True} if value.get("flip_y") else {})


def run(cfg: DictConfig) -> Any:
    """Track ``cfg.input`` with ``cfg.ckpt_path`` (null: the shipped pretrained model) into
    ``cfg.output_dir``; prints which model it uses, then the summary; returns the outputs."""
    from ev2hands.pretrained import checkpoint_label

    from .api import track_recording

    c: dict[str, Any] = OmegaConf.to_container(cfg, resolve=True)  # type: ignore[assignment]
    if c.get("ckpt_path") is None:
        from ev2hands.pretrained import pretrained_checkpoint

        c["ckpt_path"] = str(pretrained_checkpoint())
    print(f"model: {checkpoint_label(c['ckpt_path'])}", flush=True)
    if c.get("threads"):
        import torch

        torch.set_num_threads(int(c["threads"]))
    win, out = c["window"], c["outputs"]
    camera = {k: v for k, v in (c.get("camera") or {}).items() if k != "name" and v is not None}
    path, input_options = recording_source(c["input"])
    result = track_recording(
        path,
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
        read_options={**(c["read"]["options"] or {}), **input_options},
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
            "tta": c.get("tta") or "none",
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
