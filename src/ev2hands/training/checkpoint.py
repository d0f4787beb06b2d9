"""Checkpoints: weights-only reading, the network they hold, warm starts with clear mismatch errors.

A checkpoint is a Lightning checkpoint of :class:`~ev2hands.training.module.Ev2HandsModule`. Its
``hyper_parameters`` are primitives only (network config, representation, camera, loss, optimiser), so
``torch.load(..., weights_only=True)`` reads it and nothing in the file can execute code. The network is
rebuilt by name through :func:`ev2hands.model.build_network` (an allow-list), never from a ``_target_``.
The hand model (MANO or the stand-in) is not part of the weights.

A checkpoint is untrusted input: every load path (predict, ``Tracker.from_checkpoint``, evaluate,
``init_from``, resuming with ``ckpt_path``, the test phase) passes its tensors through
:func:`check_tensors`, which refuses the first one that is not a dense tensor of the expected dtype and
shape with finite values, naming the file and the tensor.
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
    "build_checkpoint_network",
    "check_inputs",
    "check_tensors",
    "check_training_checkpoint",
    "load_network",
    "load_weights",
    "network_state_dict",
    "read_checkpoint",
    "save_network_checkpoint",
]

#: Prefix of the network's tensors in the LightningModule's ``state_dict``.
NET_PREFIX = "net."
#: Input channels of each representation a checkpoint may name (``hyper_parameters.representation.name``).
REPRESENTATION_CHANNELS = {"ec": 5, "raw": 4, "lnes": 2}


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
    odd = [k for k in checkpoint["state_dict"] if not isinstance(k, str)]
    if odd:
        raise CheckpointError(
            f"{path}: field 'state_dict' has the key {odd[0]!r}: expected tensor names (strings)"
        )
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


def _kind(tensor: torch.Tensor) -> str:
    return f"{str(tensor.dtype).removeprefix('torch.')} {tuple(tensor.shape)}"


def check_tensors(
    state: Mapping[str, Any],
    expected: Mapping[str, torch.Tensor],
    source: str | os.PathLike[str],
    field: str = "state_dict",
    prefix: str = "",
) -> None:
    """Refuse the first tensor of ``state`` (in ``expected``'s order) that is unfit to load.

    Only keys in both mappings are checked (missing and unexpected keys are :func:`load_weights`'s). A
    value must be a dense (strided) tensor of ``expected[key]``'s dtype and shape whose values, when it is
    floating point or complex, are all finite.

    Args:
        state: tensors read from the checkpoint.
        expected: the tensors they replace (``net.state_dict()`` of the network the checkpoint builds).
        source: the checkpoint's path (for messages).
        field, prefix: where the tensors sit in the file, for messages: ``field['<prefix><key>']``.

    Raises:
        CheckpointError: ``<file>: tensor state_dict['net.x'] ...: expected ...``, one line.
    """
    for key, want in expected.items():
        if key not in state:
            continue
        value = state[key]
        where = f"{source}: tensor {field}[{prefix + key!r}]"
        if not isinstance(value, torch.Tensor) or value.layout != torch.strided:
            got = type(value).__name__ if not isinstance(value, torch.Tensor) else f"a {value.layout} tensor"
            raise CheckpointError(f"{where} is {got}: expected a dense tensor ({_kind(want)})")
        if value.dtype != want.dtype:
            raise CheckpointError(f"{where} has dtype {_kind(value)}: expected {_kind(want)}")
        if tuple(value.shape) != tuple(want.shape):
            raise CheckpointError(f"{where} has shape {_kind(value)}: expected {_kind(want)}")
        _check_finite(value, where)


def _check_finite(value: torch.Tensor, where: str) -> None:
    if not (value.is_floating_point() or value.is_complex()):
        return
    finite = torch.isfinite(value)
    if bool(finite.all()):
        return
    bad = int((~finite).sum())
    kinds = [name for name, mask in (("NaN", torch.isnan(value)), ("inf", torch.isinf(value))) if mask.any()]
    raise CheckpointError(
        f"{where} holds {bad} non-finite value(s) ({' and '.join(kinds)}) of {value.numel()}: "
        "expected finite weights (the run that wrote it diverged, or the file was altered)"
    )


def _check_nested_finite(node: Any, source: str | os.PathLike[str], where: str) -> None:
    """Finite values in every floating-point tensor below ``node`` (dicts and lists)."""
    if isinstance(node, torch.Tensor):
        _check_finite(node, f"{source}: tensor {where}")
    elif isinstance(node, Mapping):
        for key, value in node.items():
            _check_nested_finite(value, source, f"{where}[{key!r}]")
    elif isinstance(node, (list, tuple)):
        for index, value in enumerate(node):
            _check_nested_finite(value, source, f"{where}[{index}]")


def check_training_checkpoint(
    checkpoint: Mapping[str, Any], module: torch.nn.Module, source: str | os.PathLike[str]
) -> None:
    """Check a checkpoint that Lightning will load into ``module`` (resume, the test phase).

    The ``state_dict`` must hold exactly ``module``'s tensors (names, dtypes, shapes), all finite, and every
    floating-point tensor of ``optimizer_states`` must be finite. Raises :class:`CheckpointError`.
    """
    state = checkpoint["state_dict"]
    own = module.state_dict()
    missing = [k for k in own if k not in state]
    unexpected = [k for k in state if k not in own]
    for label, keys in (("is missing", missing), ("is not in the network", unexpected)):
        if keys:
            more = f" (and {len(keys) - 1} more)" if len(keys) > 1 else ""
            raise CheckpointError(
                f"{source}: tensor state_dict[{keys[0]!r}] {label}{more}: expected the tensors of the "
                f"network this run builds ({_describe(getattr(module, 'hparams', {}).get('net'))})"
            )
    check_tensors(state, own, source)
    try:
        _check_nested_finite(checkpoint.get("optimizer_states") or [], source, "optimizer_states")
    except RecursionError as exc:
        raise CheckpointError(f"{source}: field 'optimizer_states' is nested too deeply") from exc


def build_checkpoint_network(
    checkpoint: Mapping[str, Any], source: str | os.PathLike[str]
) -> torch.nn.Module:
    """The network that the checkpoint's ``hyper_parameters.net`` describes (through the allow-list).

    Raises:
        CheckpointError: naming the file and the field (``hyper_parameters.net.name`` for an unknown
            network, else ``hyper_parameters.net``).
    """
    from ev2hands.model import NETWORKS, build_network

    config = checkpoint["hyper_parameters"]["net"]
    field = "hyper_parameters.net"
    if isinstance(config, Mapping) and config.get("name") not in NETWORKS:
        field += ".name"
    try:
        return build_network(dict(config))
    except (ValueError, TypeError) as exc:
        raise CheckpointError(f"{source}: field '{field}' does not describe a network ({exc})") from exc


def _positive_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value > 0


def check_inputs(hparams: Mapping[str, Any], net: torch.nn.Module, source: str | os.PathLike[str]) -> None:
    """Check the checkpoint fields that say what the network reads: ``hyper_parameters.representation``
    (``name`` of :data:`REPRESENTATION_CHANNELS` matching the network's ``in_channels``; ``num_points``,
    ``window_us`` positive integers; ``counts`` a string) and ``hyper_parameters.camera`` (``None`` or
    ``width``, ``height`` positive integers and a finite 3×3 ``K``). Raises :class:`CheckpointError`."""
    rep = hparams.get("representation")
    field = "hyper_parameters.representation"
    if not isinstance(rep, Mapping):
        raise CheckpointError(f"{source}: field '{field}' is {type(rep).__name__}: expected a mapping")
    name = rep.get("name")
    if name not in REPRESENTATION_CHANNELS:
        raise CheckpointError(
            f"{source}: field '{field}.name' is {name!r}: expected one of {sorted(REPRESENTATION_CHANNELS)}"
        )
    channels = getattr(net, "in_channels", None)
    if channels is not None and int(channels) != REPRESENTATION_CHANNELS[name]:
        raise CheckpointError(
            f"{source}: field '{field}.name' is {name!r} ({REPRESENTATION_CHANNELS[name]} input channels) "
            f"but the network takes {channels}: the checkpoint was trained on another representation"
        )
    for key in ("num_points", "window_us"):
        if key in rep and not _positive_int(rep[key]):
            raise CheckpointError(
                f"{source}: field '{field}.{key}' is {rep[key]!r}: expected a positive integer"
            )
    if "counts" in rep and not isinstance(rep["counts"], str):
        raise CheckpointError(f"{source}: field '{field}.counts' is {rep['counts']!r}: expected a string")
    camera = hparams.get("camera")
    if camera is None:
        return
    field = "hyper_parameters.camera"
    if not isinstance(camera, Mapping):
        raise CheckpointError(
            f"{source}: field '{field}' is {type(camera).__name__}: expected a mapping or null"
        )
    for key in ("width", "height"):
        value = camera.get(key)
        if not _positive_int(value):
            raise CheckpointError(
                f"{source}: field '{field}.{key}' is {value!r}: expected a positive integer"
            )
    try:
        K = torch.as_tensor(camera.get("K"), dtype=torch.float64)
    except (TypeError, ValueError, RuntimeError) as exc:
        raise CheckpointError(f"{source}: field '{field}.K' is not a 3x3 matrix of numbers ({exc})") from exc
    if tuple(K.shape) != (3, 3) or not bool(torch.isfinite(K).all()):
        raise CheckpointError(
            f"{source}: field '{field}.K' must be a finite 3x3 matrix, got shape {tuple(K.shape)}"
        )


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
        strict: raise :class:`CheckpointError` on any missing, unexpected or differently shaped (or typed)
            tensor; with ``False`` load the tensors that fit and return the rest. Either way every tensor
            loaded must be finite (:func:`check_tensors`).
        source_config, target_config: network configs, compared in the message (representation / variant).

    Returns:
        ``{"missing": [...], "unexpected": [...], "shape": [...]}`` (empty lists when everything matched;
        with ``strict=False`` ``shape`` also lists the tensors of another dtype).
    """
    own = net.state_dict()
    for key, value in state.items():
        if not isinstance(value, torch.Tensor):
            where = f"{source}: tensor state_dict[{NET_PREFIX + key!r}]"
            raise CheckpointError(f"{where} is {type(value).__name__}: expected a tensor")
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    shape = sorted(k for k in set(own) & set(state) if tuple(own[k].shape) != tuple(state[k].shape))
    if not strict:  # another dtype is skipped like another shape
        shape = sorted(set(shape) | {k for k in set(own) & set(state) if own[k].dtype != state[k].dtype})
    report = {"missing": missing, "unexpected": unexpected, "shape": shape}
    if strict and (missing or unexpected or shape):
        lines = [f"{source}: checkpoint does not fit the network: {_first_misfit(state, own)}"]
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
            shown = [f"{k} {tuple(state[k].shape)}, expected {tuple(own[k].shape)}" for k in shape[:8]]
            lines.append(
                f"  {len(shape)} with another shape: {'; '.join(shown)}{' ...' if len(shape) > 8 else ''}"
            )
        lines.append("  (use strict_init=false to load only the matching tensors)")
        raise CheckpointError("\n".join(lines))
    fitting = {k: v for k, v in state.items() if k in own and k not in shape}
    check_tensors(fitting, own, source, prefix=NET_PREFIX)
    net.load_state_dict(fitting, strict=False)
    return report


def _first_misfit(state: Mapping[str, torch.Tensor], own: Mapping[str, torch.Tensor]) -> str:
    """The first tensor (in the network's order) that is missing or has another shape, else the first
    unexpected one: ``tensor state_dict['net.x'] ...: expected ...``."""
    for key, want in own.items():
        where = f"tensor state_dict[{NET_PREFIX + key!r}]"
        if key not in state:
            return f"{where} is missing: expected {_kind(want)}"
        if tuple(state[key].shape) != tuple(want.shape):
            return f"{where} has shape {_kind(state[key])}: expected {_kind(want)}"
    extra = next(k for k in state if k not in own)
    return f"tensor state_dict[{NET_PREFIX + extra!r}] is not in the network"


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
    checkpoint = read_checkpoint(path, map_location=map_location)
    hparams = dict(checkpoint["hyper_parameters"])
    net_config = dict(hparams["net"])
    net = build_checkpoint_network(checkpoint, path)
    check_inputs(hparams, net, path)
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
