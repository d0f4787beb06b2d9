"""The one LightningModule: network + weighted loss set + metrics, wired to data and loggers.

The network (:mod:`ev2hands.model`) and the losses (:mod:`ev2hands.losses`) are plain ``torch.nn`` modules
that know nothing of Lightning; this module only calls them. Its hyper-parameters are primitives (dicts of
numbers and strings), so checkpoints load with ``torch.load(..., weights_only=True)``.

Logged names: ``train/loss``, ``train/loss/<term>`` (unweighted term values), ``val/loss``, ``val/<metric>``
and ``test/<metric>`` with the metric names of :func:`ev2hands.training.evaluation.pose_metrics`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch

from .evaluation import PredictionRecorder

__all__ = [
    "Ev2HandsModule",
    "HandModelMismatchError",
    "NonFiniteLossError",
    "check_dataset_hand_model",
    "seg_warmup_total",
]


class NonFiniteLossError(RuntimeError):
    """The training loss became NaN or infinite; the run stopped and kept its last good checkpoint."""


def seg_warmup_total(weighted: Mapping[str, torch.Tensor], step: int, warmup_steps: int) -> torch.Tensor:
    """Training total of the weighted terms with a segmentation warm-up: for ``step < warmup_steps`` every
    term but ``seg`` is scaled by ``step / warmup_steps`` (a linear ramp from 0), so the segmentation, and
    with it the attention's keys, trains before the regression gradients reach it through the attention.
    Without a ``seg`` term (LNES, ``seg=none``) or with ``warmup_steps <= 0`` it is the plain sum."""
    values = dict(weighted)
    if warmup_steps > 0 and step < warmup_steps and "seg" in values:
        ramp = max(int(step), 0) / warmup_steps
        values = {name: value if name == "seg" else value * ramp for name, value in values.items()}
    total = None
    for value in values.values():
        total = value if total is None else total + value
    assert total is not None
    return total


class HandModelMismatchError(ValueError):
    """A synthetic dataset's GT was made with another hand model than the one the network decodes with."""


def check_dataset_hand_model(net: torch.nn.Module, root: str | Path) -> None:
    """Raise :class:`HandModelMismatchError` unless the dataset at ``root`` was generated with the hand model
    ``net`` decodes with.

    Compares the manifest's ``hand_model`` fields ``name`` (``"mano"`` or the stand-in's ``"standin-v1"``),
    ``num_pca_comps`` and ``flat_hand_mean`` with the network's left hand layer; the message names the
    manifest, the field and both values. A network without hand layers is not checked.
    """
    from ev2hands.data import load_manifest
    from ev2hands.data.synthetic import MANIFEST_NAME

    hands = getattr(net, "hand_models", None)
    if hands is None or len(hands) == 0:
        return
    hand = hands[0]
    path = Path(root) / MANIFEST_NAME
    recorded = load_manifest(root).get("hand_model")
    if not isinstance(recorded, Mapping) or "name" not in recorded:
        raise HandModelMismatchError(
            f"{path}: field 'hand_model.name' is missing: cannot tell which hand model made the GT "
            f"(expected a mapping with name, num_pca_comps, flat_hand_mean; regenerate the dataset)"
        )
    ours = {
        "name": str(hand.name),
        "num_pca_comps": int(hand.num_pca_comps),
        "flat_hand_mean": bool(hand.flat_hand_mean),
    }
    model_path = getattr(net, "hand_model_path", None)
    for field, value in ours.items():
        if field in recorded and recorded[field] != value:
            raise HandModelMismatchError(
                f"{path}: field 'hand_model.{field}' is {recorded[field]!r}, but the network's hand model "
                f"has {field}={value!r} (model.net.hand_model_path={model_path!r})."
                " The GT joints and MANO targets would not fit the network's hand layer: train with the "
                "hand model the dataset was generated with (model.net.hand_model_path=DIR of MANO_*.pkl, or "
                "'standin'; null follows EV2HANDS_MANO_DIR) or regenerate the dataset with this one."
            )


class Ev2HandsModule(L.LightningModule):
    """Ev2Hands training/evaluation module.

    Args:
        net: :func:`ev2hands.model.build_network` config (``name``, ``size``, ``in_channels``, ...).
        loss: loss-set config (``mode`` synthetic|real, ``weights`` by term name, ``seg_class_weights``, ...;
            ``seg_warmup_steps`` is the trainer's own: :func:`seg_warmup_total`).
        optimizer: ``name`` (adam|adamw), ``lr``, ``weight_decay`` (other keys, such as the config's
            ``finetune_lr``, are kept in the hyper-parameters and not used here).
        scheduler: ``name`` none|cosine|step (+ ``warmup_steps``, ``step_size``, ``gamma``) or ``None``.
        representation: the input representation the network reads (stored for the tracker).
        camera: the training camera (``width``, ``height``, ``K``) or ``None``.
        presence_threshold: probability above which a predicted hand counts as present.
        run: free-form primitive run information (experiment name, switches) kept in the checkpoint.
    """

    def __init__(
        self,
        net: Mapping[str, Any],
        loss: Mapping[str, Any],
        optimizer: Mapping[str, Any] | None = None,
        scheduler: Mapping[str, Any] | None = None,
        representation: Mapping[str, Any] | None = None,
        camera: Mapping[str, Any] | None = None,
        presence_threshold: float = 0.5,
        run: Mapping[str, Any] | None = None,
    ) -> None:
        super().__init__()
        from ev2hands.losses import LossSet
        from ev2hands.model import build_network

        self.save_hyperparameters(
            {
                "net": _plain(net),
                "loss": _plain(loss),
                "optimizer": _plain(optimizer or {"name": "adam", "lr": 1e-3}),
                "scheduler": _plain(scheduler) if scheduler else None,
                "representation": _plain(representation or {}),
                "camera": _plain(camera) if camera else None,
                "presence_threshold": float(presence_threshold),
                "run": _plain(run or {}),
            }
        )
        self.net = build_network(dict(self.hparams["net"]))
        loss_kwargs = dict(self.hparams["loss"])
        #: Steps of the segmentation warm-up (:func:`seg_warmup_total`); 0: none (the paper).
        self.seg_warmup_steps = int(loss_kwargs.pop("seg_warmup_steps", 0) or 0)
        # The intersection loss's faces come from the network's hand model unless the loss names its own.
        loss_kwargs.setdefault("hand_model_path", self.hparams["net"].get("hand_model_path"))
        self.loss_set = LossSet(**loss_kwargs)
        self.recorders = {stage: PredictionRecorder() for stage in ("val", "test")}
        self.last_test: dict[str, Any] | None = None
        #: ``(2,21,3)`` metres: the mean-pose baseline's prediction; when set, validation also logs its
        #: ``val/baseline_r_auc``, ``val/baseline_rr_auc`` and ``val/baseline_mpjpe_mm`` on the same windows.
        self.baseline_joints: np.ndarray | None = None
        self.nonfinite: dict[str, Any] | None = None
        self.test_tta = "none"

    @property
    def test_tta(self) -> str:
        """Test-time augmentation of the test stage: ``"none"`` or ``"mirror"``
        (:mod:`ev2hands.model.tta`; validation always runs the plain network)."""
        return self._test_tta

    @test_tta.setter
    def test_tta(self, mode: str) -> None:
        from ev2hands.model.tta import TTA_MODES

        if mode not in TTA_MODES:
            raise ValueError(f"tta must be one of {list(TTA_MODES)}, got {mode!r}")
        self._test_tta = mode
        self.__dict__["_tta_net"] = None  # built on first use, never a submodule (no state-dict keys)

    def _test_net(self) -> torch.nn.Module:
        if self._test_tta == "none":
            return self.net
        if self.__dict__["_tta_net"] is None:  # at the first test step, on the device the test runs on
            from ev2hands.model.tta import with_tta

            tta_net = with_tta(self.net, self._test_tta, self.hparams["camera"])
            self.__dict__["_tta_net"] = tta_net.to(next(self.net.parameters()).device)
        return self.__dict__["_tta_net"]

    def forward(self, events: torch.Tensor) -> dict[str, torch.Tensor]:
        """Network outputs for ``events`` (``(B,N,C)`` points or ``(B,2,H,W)`` LNES images)."""
        return self.net(events)

    def _losses(self, outputs: dict[str, torch.Tensor], batch: dict[str, Any]) -> tuple[torch.Tensor, dict]:
        """Total and unweighted terms; in training mode with the segmentation warm-up applied."""
        result = self.loss_set(outputs, batch)
        total = result.total
        if self.training and self.seg_warmup_steps > 0 and result.weighted:
            total = seg_warmup_total(result.weighted, int(self.global_step), self.seg_warmup_steps)
        return total, dict(result.terms)

    def training_step(self, batch: dict[str, Any], batch_idx: int) -> torch.Tensor | None:
        outputs = self.net(batch["events"])
        total, terms = self._losses(outputs, batch)
        if not torch.isfinite(total):
            self._stop_on_nonfinite(total, terms)
            return None
        batch_size = int(batch["events"].shape[0])
        self.log("train/loss", total.detach(), prog_bar=True, batch_size=batch_size)
        for name, value in terms.items():
            self.log(f"train/loss/{name}", value.detach(), batch_size=batch_size)
        return total

    def _stop_on_nonfinite(self, total: torch.Tensor, terms: dict[str, torch.Tensor]) -> None:
        """Skip this step (weights stay good), save them as ``last.ckpt`` and stop the run."""
        bad = sorted(name for name, value in terms.items() if not torch.isfinite(value).all())
        self.nonfinite = {"step": int(self.global_step), "value": float(total.detach()), "terms": bad}
        trainer = self._trainer
        if trainer is not None:
            directory = _checkpoint_dir(trainer)
            if directory is not None:
                path = Path(directory) / "last.ckpt"
                trainer.save_checkpoint(str(path))
                self.nonfinite["checkpoint"] = str(path)
            trainer.should_stop = True

    def _eval_step(self, stage: str, batch: dict[str, Any]) -> None:
        outputs = (self._test_net() if stage == "test" else self.net)(batch["events"])
        batch_size = int(batch["events"].shape[0])
        if (
            bool(batch.get("has_mano", torch.ones(1, dtype=torch.bool)).all())
            or self.hparams["loss"].get("mode") == "real"
        ):
            total, _ = self._losses(outputs, batch)
            if torch.isfinite(total):
                self.log(f"{stage}/loss", total.detach(), batch_size=batch_size, sync_dist=True)
        self.recorders[stage].update(outputs, batch, float(self.hparams["presence_threshold"]))

    def validation_step(self, batch: dict[str, Any], batch_idx: int) -> None:
        self._eval_step("val", batch)

    def test_step(self, batch: dict[str, Any], batch_idx: int) -> None:
        self._eval_step("test", batch)

    def on_validation_epoch_start(self) -> None:
        self.recorders["val"].reset()

    def on_test_epoch_start(self) -> None:
        self.recorders["test"].reset()

    def _log_metrics(self, stage: str) -> dict[str, float]:
        recorder = self.recorders[stage]
        if recorder.num_samples == 0:
            return {}
        metrics = recorder.compute(faces=self._faces())
        for name, value in metrics.items():
            if value is not None and math.isfinite(value):
                self.log(f"{stage}/{name}", float(value), prog_bar=name in ("r_auc", "mpjpe_mm"))
        return metrics

    def on_validation_epoch_end(self) -> None:
        self._log_metrics("val")
        data = self.recorders["val"].arrays() if self.baseline_joints is not None else None
        if data is not None and len(data["gt_joints"]):
            from .prior import mean_pose_metrics

            values = mean_pose_metrics(self.baseline_joints, data["gt_joints"], data["present"])
            for name in ("r_auc", "rr_auc", "mpjpe_mm"):
                if values.get(name) is not None and math.isfinite(values[name]):
                    self.log(f"val/baseline_{name}", float(values[name]))

    def on_test_epoch_end(self) -> None:
        metrics = self._log_metrics("test")
        self.last_test = {"metrics": metrics, "predictions": self.recorders["test"].arrays()}

    def _faces(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Faces ``(F,3)`` of the left and right hand model the network decodes with (for Coll%)."""
        hands = getattr(self.net, "hand_models", None)
        if hands is None or len(hands) != 2:
            return None
        return tuple(np.asarray(hand.faces.detach().cpu()) for hand in hands)  # type: ignore[return-value]

    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        """Keep the torch RNG state (dropout): ``ckpt_path=`` resumes exactly (weights-only safe)."""
        checkpoint["ev2hands_rng"] = {"torch": torch.get_rng_state()}
        if torch.cuda.is_available():
            checkpoint["ev2hands_rng"]["cuda"] = torch.cuda.get_rng_state_all()

    def on_load_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        state = checkpoint.get("ev2hands_rng")
        if isinstance(state, dict) and torch.is_tensor(state.get("torch")):
            torch.set_rng_state(state["torch"].cpu())
            if (
                "cuda" in state
                and torch.cuda.is_available()
                and len(state["cuda"]) == torch.cuda.device_count()
            ):
                torch.cuda.set_rng_state_all(state["cuda"])

    def configure_optimizers(self) -> Any:
        cfg = dict(self.hparams["optimizer"])
        name = str(cfg.get("name", "adam")).lower()
        kwargs = {"lr": float(cfg.get("lr", 1e-3)), "weight_decay": float(cfg.get("weight_decay", 0.0))}
        optimizers = {"adam": torch.optim.Adam, "adamw": torch.optim.AdamW}
        if name not in optimizers:
            raise ValueError(
                f"model.optimizer.name: unknown optimiser {name!r}; expected one of {sorted(optimizers)}"
            )
        optimizer = optimizers[name](self.parameters(), **kwargs)
        scheduler = _build_scheduler(optimizer, self.hparams["scheduler"], self._max_steps())
        if scheduler is None:
            return optimizer
        return {"optimizer": optimizer, "lr_scheduler": {"scheduler": scheduler, "interval": "step"}}

    def _max_steps(self) -> int:
        trainer = self._trainer
        steps = int(getattr(trainer, "max_steps", -1) or -1) if trainer is not None else -1
        if steps <= 0 and trainer is not None:
            try:
                steps = int(trainer.estimated_stepping_batches)
            except Exception:
                steps = -1
        return steps if steps > 0 else 10_000


def _build_scheduler(
    optimizer: torch.optim.Optimizer, cfg: Mapping[str, Any] | None, max_steps: int
) -> torch.optim.lr_scheduler.LRScheduler | None:
    if not cfg:
        return None
    name = str(cfg.get("name", "none")).lower()
    if name == "none":
        return None
    warmup = max(int(cfg.get("warmup_steps", 0)), 0)
    if name == "cosine":
        floor = float(cfg.get("min_lr_fraction", 0.05))

        def factor(step: int) -> float:
            if step < warmup:
                return (step + 1) / warmup
            progress = min((step - warmup) / max(max_steps - warmup, 1), 1.0)
            return floor + (1.0 - floor) * 0.5 * (1.0 + math.cos(math.pi * progress))

    elif name == "step":
        step_size, gamma = max(int(cfg.get("step_size", 10_000)), 1), float(cfg.get("gamma", 0.5))

        def factor(step: int) -> float:
            scale = (step + 1) / warmup if step < warmup else 1.0
            return scale * gamma ** (step // step_size)

    else:
        raise ValueError(f"model.scheduler.name: unknown scheduler {name!r}; expected none, cosine or step")
    return torch.optim.lr_scheduler.LambdaLR(optimizer, factor)


def _checkpoint_dir(trainer: L.Trainer) -> str | None:
    callback = getattr(trainer, "checkpoint_callback", None)
    directory = getattr(callback, "dirpath", None)
    if directory:
        return str(directory)
    return None


def _plain(value: Any) -> Any:
    """Primitive copy of a (possibly OmegaConf) mapping/sequence: dict, list, str, int, float, bool, None."""
    try:
        from omegaconf import DictConfig, ListConfig, OmegaConf

        if isinstance(value, (DictConfig, ListConfig)):
            value = OmegaConf.to_container(value, resolve=True)
    except ImportError:  # pragma: no cover
        pass
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    if value is None or isinstance(value, (str, int, float, bool)):
        return value
    raise TypeError(f"hyper-parameter value {value!r} of type {type(value).__name__} is not a primitive")
