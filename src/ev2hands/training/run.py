"""``train(cfg)`` and ``evaluate(cfg)``: the runs behind ``python -m ev2hands`` and ``ev2hands.evaluate``.

Pattern of lightning-hydra-template: seed first, instantiate data / model / callbacks / loggers / trainer
from the composed config, fit, test on the best validation checkpoint, write the run files, return the
metrics. Run-directory files (all written atomically):

* ``.hydra/config.yaml`` (Hydra), ``run_info.json`` (name, switches, data, prior, paths),
* ``csv/metrics.csv`` (``logger=csv``), ``checkpoints/best.ckpt`` and ``checkpoints/last.ckpt``,
* ``metrics.json``: the final test metrics (``test/r_auc``, ``test/rr_auc``, ``test/r_auc_50``,
  ``test/mpjpe_mm``, ``test/coll_pct``, ``test/seg_miou``, ...) and the mean-pose baseline's
  (``baseline/r_auc``, ...) on the same windows,
* ``test_predictions.npz``: ``pred_joints``, ``gt_joints`` ``(N,2,21,3)`` metres, ``present`` ``(N,2)``,
  ``pred_present``, ``presence_prob``, ``t_end_us``, ``action``,
* ``pck_curves.png``: R-PCK / RR-PCK curves of the model and of the baseline.
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf

from .prior import TrainingPrior, compute_prior, mean_pose_metrics

__all__ = ["evaluate", "resolve_output_dir", "train", "write_run_files"]

log = logging.getLogger("ev2hands")

SWITCHES = ("representation", "attention", "rotation", "seg", "ial", "finetune")
#: The data keys that decide which windows a split is cut into; recorded in the checkpoint
#: (``run.data_windows``) so that ``ev2hands.evaluate`` re-tests on the windows the run was tested on.
WINDOW_KEYS = ("window", "window_us", "stride_us", "min_events", "count", "count_stride")
DATA_WINDOWS = ("checkpoint", "config")


def data_windowing(data: Any) -> dict[str, Any]:
    """The datamodule target and windowing keys (:data:`WINDOW_KEYS`) of a ``data`` config node."""
    node = _container(data)
    return {"target": node.get("_target_"), **{k: node[k] for k in WINDOW_KEYS if k in node}}


def _command_line_data_keys(cfg: DictConfig) -> set[str]:
    """``data.<key>`` names set on the command line (Hydra's task overrides), e.g. ``{"window"}``."""
    from hydra.core.hydra_config import HydraConfig

    if HydraConfig.initialized():
        overrides = list(HydraConfig.get().overrides.task)
    else:
        overrides = OmegaConf.select(cfg, "hydra.overrides.task", default=None) or []
    keys = set()
    for item in overrides:
        name = str(item).split("=", 1)[0].lstrip("+~")
        if name.startswith("data."):
            keys.add(name.split(".", 2)[1])
    return keys


def resolve_output_dir(cfg: DictConfig) -> Path:
    """The run directory: Hydra's output dir when running under Hydra, else ``cfg.paths.output_dir``."""
    try:
        from hydra.core.hydra_config import HydraConfig

        if HydraConfig.initialized():
            return Path(HydraConfig.get().runtime.output_dir)
    except (ImportError, ValueError):
        pass
    return Path(str(OmegaConf.select(cfg, "paths.output_dir", default="outputs")))


def _container(node: Any) -> Any:
    return OmegaConf.to_container(node, resolve=True) if isinstance(node, DictConfig) else node


def _camera_of(datamodule: Any) -> dict[str, Any] | None:
    """The synthetic dataset's camera (manifest), or ``None`` for data without one fixed camera."""
    if not datamodule_has_mano(datamodule):
        return None
    from ev2hands.data import load_manifest

    camera = load_manifest(datamodule.root).get("camera")
    if not isinstance(camera, Mapping):
        return None
    return {"width": int(camera["width"]), "height": int(camera["height"]), "K": camera["K"]}


def _instantiate_dict(node: Any, what: str) -> list[Any]:
    """Instantiate every ``_target_`` entry of a ``{name: config}`` mapping (callbacks, loggers)."""
    from hydra.utils import instantiate

    objects = []
    if not node:
        return objects
    for name, conf in node.items():
        if isinstance(conf, DictConfig) and "_target_" in conf:
            objects.append(instantiate(conf))
        elif conf is not None:
            raise ValueError(f"{what}.{name}: expected a config with _target_, got {conf!r}")
    return objects


def build_module(cfg: DictConfig, camera: Mapping[str, Any] | None) -> Any:
    """The :class:`Ev2HandsModule` of a composed training config."""
    from .module import Ev2HandsModule

    model = cfg.model
    run_info: dict[str, Any] = {"name": str(cfg.name), **{k: str(cfg[k].name) for k in SWITCHES if k in cfg}}
    if "data" in cfg:
        run_info["data_windows"] = data_windowing(cfg.data)
    net = dict(_container(model.net))
    if net.get("name") == "lnes":
        for key in ("attention", "seg_key_grad", "global_context"):
            net.pop(key, None)  # the LNES CNN has no segmentation, attention or regressor heads
    return Ev2HandsModule(
        net=net,
        loss=_container(cfg.loss),
        optimizer=_container(model.optimizer),
        scheduler=_container(model.get("scheduler")),
        representation=_container(cfg.representation),
        camera=camera,
        presence_threshold=float(model.get("presence_threshold", 0.5)),
        run=run_info,
    )


def _init_from(module: Any, path: str, strict: bool) -> dict[str, list[str]]:
    from .checkpoint import load_weights, network_state_dict, read_checkpoint

    checkpoint = read_checkpoint(path)
    source = checkpoint["hyper_parameters"].get("net")
    report = load_weights(module.net, network_state_dict(checkpoint), path, strict=strict,
                          source_config=source, target_config=module.hparams["net"])  # fmt: skip
    skipped = report["missing"] + report["unexpected"] + report["shape"]
    log.info("init_from %s: weights loaded%s", path, f", {len(skipped)} tensors skipped" if skipped else "")
    return report


def _best_checkpoint(trainer: Any, output_dir: Path) -> str | None:
    """The best validation checkpoint, only when it is a file of this run's own ``checkpoints/`` folder.

    ``best_model_path`` comes back from a resumed checkpoint's callback state, which can name any file
    (another run's ``best.ckpt``); anything outside ``<output_dir>/checkpoints`` is ignored (with a
    warning) and the final weights are tested instead.
    """
    callback = getattr(trainer, "checkpoint_callback", None)
    best = str(getattr(callback, "best_model_path", "") or "") if callback is not None else ""
    if not best:
        return None
    own = (output_dir / "checkpoints").resolve()
    path = Path(best).resolve()
    if path.parent != own or not path.is_file():
        log.warning("test: best_model_path %s is not a checkpoint of this run (%s): the final weights are "
                    "tested", best, own)  # fmt: skip
        return None
    return str(path)


def _ensure_last_checkpoint(trainer: Any, output_dir: Path) -> Path:
    """``checkpoints/last.ckpt`` holds the final state of the fit: written again unless it already has the
    trainer's last step (a run that stopped between validations, or on ``max_steps`` mid-epoch)."""
    from .checkpoint import read_checkpoint

    directory = Path(
        getattr(getattr(trainer, "checkpoint_callback", None), "dirpath", None) or output_dir / "checkpoints"
    )
    path = directory / "last.ckpt"
    if path.is_file():
        try:
            if int(read_checkpoint(path).get("global_step", -1)) == int(trainer.global_step):
                return path
        except (OSError, ValueError, RuntimeError):
            pass  # unreadable: write it again
    directory.mkdir(parents=True, exist_ok=True)
    trainer.save_checkpoint(str(path))
    return path


def _finish_wandb() -> None:
    try:
        import wandb

        if wandb.run is not None:
            wandb.finish()
    except ImportError:  # pragma: no cover
        pass


def train(cfg: DictConfig) -> dict[str, float]:
    """Fit (unless ``train=false``), test on the best validation checkpoint, write the run files.

    Returns the final metrics (``test/*``, ``baseline/*`` and the trainer's last ``val/*``) as floats.
    """
    import lightning as L
    from hydra.utils import instantiate

    from .checkpoint import check_training_checkpoint, read_checkpoint
    from .module import NonFiniteLossError, check_dataset_hand_model

    output_dir = resolve_output_dir(cfg)
    output_dir.mkdir(parents=True, exist_ok=True)
    if cfg.get("seed") is not None:
        L.seed_everything(int(cfg.seed), workers=True, verbose=False)
    try:
        datamodule = instantiate(cfg.data)
        datamodule.prepare_data()
        camera = _camera_of(datamodule)
        module = build_module(cfg, camera)
        if datamodule_has_mano(datamodule):  # GT made with another hand model would train silently
            check_dataset_hand_model(module.net, datamodule.root)
        if cfg.get("ckpt_path"):
            # clear errors before Lightning touches it: layout, tensors, finite weights and optimiser state
            check_training_checkpoint(read_checkpoint(cfg.ckpt_path), module, cfg.ckpt_path)
        if cfg.get("init_from"):
            _init_from(module, str(cfg.init_from), bool(cfg.get("strict_init", True)))
        prior = None
        needs_prior = bool(cfg.get("output_prior", True)) or bool(cfg.get("test", True))
        if needs_prior and datamodule_has_mano(datamodule):
            prior = compute_prior(datamodule, max_samples=int(cfg.get("prior_samples", 2048)))
            module.baseline_joints = prior.mean_joints
            if cfg.get("output_prior", True) and not cfg.get("init_from") and not cfg.get("ckpt_path"):
                module.net.set_output_prior(**prior.network_prior())
        callbacks = _instantiate_dict(cfg.get("callbacks"), "callbacks")
        loggers = _instantiate_dict(cfg.get("logger"), "logger")
        if not loggers:  # a learning-rate monitor needs a logger (logger=none)
            callbacks = [c for c in callbacks if type(c).__name__ != "LearningRateMonitor"]
        trainer = instantiate(cfg.trainer, callbacks=callbacks, logger=loggers or False)
        module.test_tta = str(cfg.get("tta") or "none")
        _write_json(output_dir / "run_info.json", _run_info(cfg, output_dir, prior, module))
        if cfg.get("train", True):
            trainer.fit(module, datamodule=datamodule, ckpt_path=cfg.get("ckpt_path"))
            if module.nonfinite is not None:
                bad = module.nonfinite
                raise NonFiniteLossError(
                    f"training loss became non-finite ({bad['value']}) at step {bad['step']}"
                    f"{' in terms ' + ', '.join(bad['terms']) if bad['terms'] else ''}; the run stopped. "
                    f"Last good weights: {bad.get('checkpoint', 'not saved (no checkpoint callback)')}. "
                    "Lower model.optimizer.lr, check the data (python -m ev2hands.data) or the loss weights."
                )
            _ensure_last_checkpoint(trainer, output_dir)
        metrics: dict[str, float] = {}
        if cfg.get("test", True):
            best = _best_checkpoint(trainer, output_dir) if cfg.get("train", True) else None
            if best is not None:
                check_training_checkpoint(read_checkpoint(best), module, best)
            trainer.test(module, datamodule=datamodule, ckpt_path=best, weights_only=True)
            metrics = write_run_files(output_dir, module, prior)
            metrics["best_checkpoint"] = best or ""  # type: ignore[assignment]
        for key, value in trainer.callback_metrics.items():
            if key.startswith("val/"):
                metrics.setdefault(key, float(value))
        return metrics
    finally:
        _finish_wandb()


def datamodule_has_mano(datamodule: Any) -> bool:
    """Whether the data carries MANO parameters (synthetic) rather than joints only (real)."""
    from ev2hands.data import SyntheticEventsDataModule

    return isinstance(datamodule, SyntheticEventsDataModule)


def _run_info(cfg: DictConfig, output_dir: Path, prior: TrainingPrior | None, module: Any) -> dict[str, Any]:
    net = module.net
    return {
        "name": str(cfg.name),
        "switches": {k: str(cfg[k].name) for k in SWITCHES if k in cfg},
        "model_size": str(module.hparams["net"].get("size", "")),
        "num_parameters": int(sum(p.numel() for p in net.parameters())),
        "data": {"target": str(cfg.data.get("_target_", "")), "root": str(cfg.data.get("root", ""))},
        "seed": cfg.get("seed"),
        "init_from": cfg.get("init_from"),
        "ckpt_path": cfg.get("ckpt_path"),
        "output_dir": str(output_dir),
        "prior_samples": prior.num_samples if prior is not None else 0,
        "test_tta": module.test_tta,
    }


def write_run_files(output_dir: Path, module: Any, prior: TrainingPrior | None) -> dict[str, float]:
    """``metrics.json``, ``test_predictions.npz`` and ``pck_curves.png`` from the module's last test."""
    result = module.last_test or {"metrics": {}, "predictions": module.recorders["test"].arrays()}
    predictions = result["predictions"]
    metrics = {f"test/{k}": float(v) for k, v in result["metrics"].items() if v is not None}
    baseline_joints = None
    if prior is not None and len(predictions["gt_joints"]):
        baseline_joints = np.broadcast_to(prior.mean_joints, predictions["gt_joints"].shape)
        for key, value in mean_pose_metrics(
            prior.mean_joints, predictions["gt_joints"], predictions["present"]
        ).items():
            metrics[f"baseline/{key}"] = float(value)
    metrics["test/num_windows"] = float(len(predictions["gt_joints"]))
    metrics["test/tta_mirror"] = float(module.test_tta == "mirror")
    _write_json(output_dir / "metrics.json", {k: _json_float(v) for k, v in sorted(metrics.items())})
    _write_npz(output_dir / "test_predictions.npz", predictions)
    if len(predictions["gt_joints"]):
        from .plots import plot_pck_curves

        plot_pck_curves(output_dir / "pck_curves.png", predictions, baseline_joints)
    return metrics


def _json_float(value: float) -> float | None:
    return None if isinstance(value, float) and not math.isfinite(value) else value


def _write_json(path: Path, data: Any) -> None:
    from ev2hands._atomic import atomic_write

    atomic_write(path, lambda tmp: tmp.write_text(json.dumps(data, indent=2) + "\n"))


def _write_npz(path: Path, arrays: Mapping[str, np.ndarray]) -> None:
    from ev2hands._atomic import atomic_write

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as handle:  # a file object: numpy must not append ".npz" to the name
            np.savez_compressed(handle, **arrays)

    atomic_write(path, write)


def _apply_checkpoint_windows(
    cfg: DictConfig, data_cfg: dict[str, Any], hparams: Mapping[str, Any], checkpoint_path: Path
) -> None:
    """``data_windows=checkpoint`` (default): the windowing the run was tested with replaces the data
    group's, for the same datamodule and except keys given on the command line; ``config``: the data
    group's as composed."""
    mode = str(cfg.get("data_windows", "checkpoint"))
    if mode not in DATA_WINDOWS:
        raise ValueError(f"data_windows must be one of {list(DATA_WINDOWS)}, got {mode!r}")
    recorded = (hparams.get("run") or {}).get("data_windows")
    if mode != "checkpoint" or not isinstance(recorded, Mapping):
        return
    if recorded.get("target") != data_cfg.get("_target_"):
        log.info("evaluate: %s was tested on %s, not %s: the data group's windows are used",
                 checkpoint_path, recorded.get("target"), data_cfg.get("_target_"))  # fmt: skip
        return
    explicit = _command_line_data_keys(cfg)
    applied = {k: recorded[k] for k in WINDOW_KEYS if k in recorded and k in data_cfg and k not in explicit}
    data_cfg.update(applied)
    if applied:
        log.info(
            "evaluate: the checkpoint's test windows %s (data_windows=config: the data group's)", applied
        )


def _module_from_checkpoint(checkpoint: Mapping[str, Any], path: Path) -> Any:
    """The :class:`Ev2HandsModule` of a checkpoint's ``hyper_parameters`` (weights not loaded yet).

    Raises ``CheckpointError`` naming the file and the field that does not describe a module.
    """
    from .checkpoint import CheckpointError, build_checkpoint_network, check_inputs
    from .module import Ev2HandsModule

    hparams = checkpoint["hyper_parameters"]
    check_inputs(hparams, build_checkpoint_network(checkpoint, path), path)  # net, representation, camera
    kinds = {"loss": Mapping, "optimizer": Mapping, "scheduler": Mapping, "run": Mapping,
             "presence_threshold": (int, float)}  # fmt: skip
    for key, kind in kinds.items():
        value = hparams.get(key)
        if value is not None and (not isinstance(value, kind) or isinstance(value, bool)):
            raise CheckpointError(
                f"{path}: field 'hyper_parameters.{key}' is {type(value).__name__}: expected "
                f"{'a number' if key == 'presence_threshold' else 'a mapping'}"
            )
    try:
        return Ev2HandsModule(
            net=hparams["net"], loss=hparams.get("loss") or {"mode": "synthetic"},
            optimizer=hparams.get("optimizer"), scheduler=hparams.get("scheduler"),
            representation=hparams.get("representation"), camera=hparams.get("camera"),
            presence_threshold=float(hparams.get("presence_threshold", 0.5)), run=hparams.get("run"),
        )  # fmt: skip
    except (ValueError, TypeError, KeyError) as exc:
        raise CheckpointError(
            f"{path}: field 'hyper_parameters.loss' does not describe the losses ({exc})"
        ) from exc


def checkpoint_module_and_data(cfg: DictConfig) -> tuple[Any, Any]:
    """``cfg.ckpt_path``'s module (weights loaded, every checkpoint check done before any data is read) and
    ``cfg.data``'s datamodule encoding the data the way the checkpoint's network was trained (its
    representation; its run's test windows unless ``data_windows=config`` or given on the command line)."""
    from hydra.utils import instantiate

    from .checkpoint import load_weights, network_state_dict, read_checkpoint

    checkpoint_path = Path(str(cfg.ckpt_path))
    checkpoint = read_checkpoint(checkpoint_path)
    hparams = checkpoint["hyper_parameters"]
    # field and tensor errors before any data is read
    module = _module_from_checkpoint(checkpoint, checkpoint_path)
    load_weights(module.net, network_state_dict(checkpoint), checkpoint_path, strict=True,
                 source_config=hparams["net"], target_config=module.hparams["net"])  # fmt: skip
    representation = dict(hparams.get("representation") or {})
    data_cfg = OmegaConf.to_container(cfg.data, resolve=False)
    assert isinstance(data_cfg, dict)
    for key in ("num_points", "counts"):
        if key in representation:
            data_cfg[key] = representation[key]
    if "name" in representation:
        data_cfg["representation"] = representation["name"]
    if representation.get("name") == "lnes" and "window_us" in representation:
        data_cfg["lnes_window_us"] = representation["window_us"]
    _apply_checkpoint_windows(cfg, data_cfg, hparams, checkpoint_path)
    data_node = OmegaConf.create(data_cfg)
    data_node._set_parent(cfg)  # interpolations such as ${seed} still resolve against the root
    datamodule = instantiate(data_node)
    datamodule.prepare_data()
    return module, datamodule


def evaluate(cfg: DictConfig) -> dict[str, float]:
    """Re-test ``cfg.ckpt_path`` on ``cfg.data``'s test split into ``metrics.json`` and predictions.

    The network and its representation come from the checkpoint (``cfg.representation`` is replaced by the
    checkpoint's, so the data is encoded the way the network was trained), and so do the test windows
    (``data.window``, ``count``, ...: see :data:`WINDOW_KEYS`) unless ``data_windows=config`` or the key is
    given on the command line.
    """
    from hydra.utils import instantiate

    checkpoint_path = Path(str(cfg.ckpt_path))
    module, datamodule = checkpoint_module_and_data(cfg)
    module.test_tta = str(cfg.get("tta") or "none")
    output_dir = Path(cfg.output_dir) if cfg.get("output_dir") else checkpoint_path.parent.parent / "eval"
    output_dir.mkdir(parents=True, exist_ok=True)
    loggers = _instantiate_dict(cfg.get("logger"), "logger")
    trainer = instantiate(
        cfg.trainer, logger=loggers or False, callbacks=[], default_root_dir=str(output_dir)
    )
    trainer.test(module, datamodule=datamodule)
    prior = compute_prior(datamodule, split="train") if datamodule_has_mano(datamodule) else None
    metrics = write_run_files(output_dir, module, prior)
    metrics["output_dir"] = str(output_dir)  # type: ignore[assignment]
    return metrics
