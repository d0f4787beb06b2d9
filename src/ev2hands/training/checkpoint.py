"""Checkpoints: weights-only reading, the network they hold, warm starts with clear mismatch errors.

A checkpoint is a Lightning checkpoint of :class:`~ev2hands.training.module.Ev2HandsModule`. Its
``hyper_parameters`` are primitives only (network config, representation, camera, loss, optimiser), so
``torch.load(..., weights_only=True)`` reads it and nothing in the file can execute code. The network is
rebuilt by name through :func:`ev2hands.model.build_network` (an allow-list), never from a ``_target_``.
The hand model (MANO or the stand-in) is not part of the weights.
"""

from __future__ import annotations

import os
import pickle
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

__all__ = [
    "CheckpointError",
    "LoadedNetwork",
    "load_network",
    "load_weights",
    "network_state_dict",
    "read_checkpoint",
    "save_network_checkpoint",
]

#: Prefix of the network's tensors in the LightningModule's ``state_dict``.
NET_PREFIX = "net."


class CheckpointError(ValueError):
    """A checkpoint that cannot be read or does not fit the network it is loaded into."""


def read_checkpoint(path: str | os.PathLike[str], map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Read a Lightning checkpoint with ``weights_only=True`` and check its layout.

    Raises:
        FileNotFoundError: the file does not exist.
        CheckpointError: not a torch checkpoint, one that needs pickled objects (refused), or one without
            ``state_dict`` / ``hyper_parameters``; the message names the file.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(
            f"checkpoint {path} does not exist" + (" (it is a directory)" if path.is_dir() else "")
        )
    try:
        checkpoint = torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as exc:
        raise CheckpointError(
            f"{path}: refused to load: the file needs objects beyond tensors and plain containers "
            f"(weights_only=True); ev2hands checkpoints never do ({str(exc).splitlines()[0]})"
        ) from exc
    except (RuntimeError, EOFError, OSError, ValueError) as exc:
        raise CheckpointError(f"{path}: not a readable torch checkpoint ({exc})") from exc
    if not isinstance(checkpoint, dict) or not isinstance(checkpoint.get("state_dict"), Mapping):
        raise CheckpointError(f"{path}: field 'state_dict' is missing: not a Lightning checkpoint")
    hparams = checkpoint.get("hyper_parameters")
    if not isinstance(hparams, Mapping) or not isinstance(hparams.get("net"), Mapping):
        raise CheckpointError(
            f"{path}: field 'hyper_parameters.net' is missing: not an ev2hands checkpoint "
            "(expected one written by python -m ev2hands)"
        )
    return checkpoint


def network_state_dict(checkpoint: Mapping[str, Any]) -> dict[str, torch.Tensor]:
    """The network's tensors of a checkpoint, without the ``net.`` prefix."""
    state = checkpoint["state_dict"]
    return {key[len(NET_PREFIX) :]: value for key, value in state.items() if key.startswith(NET_PREFIX)}


def _describe(config: Mapping[str, Any] | None) -> str:
    if not config:
        return "unknown network"
    keys = ("name", "size", "in_channels", "attention", "rotation", "num_pca_comps", "presence")
    return ", ".join(f"{k}={config[k]}" for k in keys if k in config)


def load_weights(
    net: torch.nn.Module,
    state: Mapping[str, torch.Tensor],
    source: str | os.PathLike[str],
    strict: bool = True,
    source_config: Mapping[str, Any] | None = None,
    target_config: Mapping[str, Any] | None = None,
) -> dict[str, list[str]]:
    """Load ``state`` into ``net``, naming every mismatched key instead of a bare ``RuntimeError``.

    Args:
        net: the network to fill.
        state: tensors keyed like ``net.state_dict()``.
        source: the checkpoint's path (for messages).
        strict: raise :class:`CheckpointError` on any missing, unexpected or differently shaped tensor; with
            ``False`` load the tensors that fit and return the rest.
        source_config, target_config: network configs, compared in the message (representation / variant).

    Returns:
        ``{"missing": [...], "unexpected": [...], "shape": [...]}`` (empty lists when everything matched).
    """
    own = net.state_dict()
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    shape = sorted(k for k in set(own) & set(state) if tuple(own[k].shape) != tuple(state[k].shape))
    report = {"missing": missing, "unexpected": unexpected, "shape": shape}
    if strict and (missing or unexpected or shape):
        lines = [f"{source}: checkpoint does not fit the network"]
        if source_config is not None or target_config is not None:
            lines.append(f"  checkpoint: {_describe(source_config)}")
            lines.append(f"  network:    {_describe(target_config)}")
            if source_config and target_config:
                differ = [k for k in sorted(set(source_config) | set(target_config))
                          if source_config.get(k) != target_config.get(k)]  # fmt: skip
                if differ:
                    pairs = [f"{k} ({source_config.get(k)!r} vs {target_config.get(k)!r})" for k in differ]
                    lines.append("  differing settings: " + ", ".join(pairs))
        for label, keys in (("missing from checkpoint", missing), ("not in network", unexpected)):
            if keys:
                lines.append(f"  {len(keys)} {label}: {', '.join(keys[:8])}{' ...' if len(keys) > 8 else ''}")
        if shape:
            shown = [f"{k} {tuple(state[k].shape)} vs {tuple(own[k].shape)}" for k in shape[:8]]
            lines.append(
                f"  {len(shape)} with another shape: {'; '.join(shown)}{' ...' if len(shape) > 8 else ''}"
            )
        lines.append("  (use strict_init=false to load only the matching tensors)")
        raise CheckpointError("\n".join(lines))
    fitting = {k: v for k, v in state.items() if k in own and k not in shape}
    net.load_state_dict(fitting, strict=False)
    return report


@dataclass
class LoadedNetwork:
    """A network rebuilt from a checkpoint, in eval mode, with what it was trained on."""

    net: torch.nn.Module
    representation: dict[str, Any]
    camera: dict[str, Any] | None
    hparams: dict[str, Any]
    path: Path
    info: dict[str, Any] = field(default_factory=dict)


def load_network(path: str | os.PathLike[str], map_location: str | torch.device = "cpu") -> LoadedNetwork:
    """Rebuild the network of an ev2hands checkpoint (weights-only read; eval mode).

    ``.representation`` is the input it expects (``name`` ec|raw|lnes, ``num_points``, ``counts``,
    ``window_us`` for LNES), ``.camera`` the training camera (``width``, ``height``, ``K``) or ``None``.
    """
    from ev2hands.model import build_network

    checkpoint = read_checkpoint(path, map_location=map_location)
    hparams = dict(checkpoint["hyper_parameters"])
    net_config = dict(hparams["net"])
    try:
        net = build_network(net_config)
    except (ValueError, TypeError) as exc:
        raise CheckpointError(
            f"{path}: field 'hyper_parameters.net' does not describe a network ({exc})"
        ) from exc
    load_weights(net, network_state_dict(checkpoint), path, strict=True, source_config=net_config,
                 target_config=net_config)  # fmt: skip
    net.to(map_location).eval()
    representation = dict(hparams.get("representation") or {})
    camera = hparams.get("camera")
    info = {k: checkpoint.get(k) for k in ("epoch", "global_step") if k in checkpoint}
    return LoadedNetwork(net, representation, dict(camera) if camera else None, hparams, Path(path), info)


def save_network_checkpoint(
    path: str | os.PathLike[str],
    net: torch.nn.Module,
    representation: Mapping[str, Any],
    camera: Mapping[str, Any] | None = None,
    net_config: Mapping[str, Any] | None = None,
) -> Path:
    """Write a minimal ev2hands checkpoint of ``net`` (atomically), readable by :func:`load_network`.

    ``net_config`` is the ``build_network`` config; by default ``net.config``.
    """
    config = dict(net_config if net_config is not None else getattr(net, "config", {}) or {})
    if "name" not in config:
        raise ValueError("save_network_checkpoint: net_config (or net.config) must name the network ('name')")
    checkpoint = {
        "state_dict": {NET_PREFIX + k: v.detach().cpu() for k, v in net.state_dict().items()},
        "hyper_parameters": {
            "net": config,
            "representation": dict(representation),
            "camera": dict(camera) if camera else None,
        },
        "epoch": 0,
        "global_step": 0,
        "pytorch-lightning_version": _lightning_version(),
    }
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        torch.save(checkpoint, tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def _lightning_version() -> str:
    try:
        import lightning

        return str(lightning.__version__)
    except ImportError:  # pragma: no cover
        return "unknown"
