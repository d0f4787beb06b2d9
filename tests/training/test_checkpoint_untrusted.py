"""Checkpoints are untrusted input (issue 18 §1): every load path refuses a non-finite, misshapen or
mistyped tensor with one error naming the file and the tensor, and the test phase never loads a checkpoint
from outside its own run."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest
import torch

from ev2hands.training.checkpoint import CheckpointError, load_network
from ev2hands.training.run import evaluate, train

#: One tensor (``net.prior_global_orient``, float32 (2, 3)) or all of them, made unfit to load.
HOSTILE: dict[str, tuple[Callable[[dict], None], str]] = {
    "all_nan": (
        lambda sd: sd.update(
            {k: torch.full_like(v, float("nan")) for k, v in sd.items() if v.is_floating_point()}
        ),
        r"non-finite value\(s\) \(NaN\)",
    ),
    "one_nan": (
        lambda sd: sd["net.prior_global_orient"].__setitem__((0, 1), float("nan")),
        r"tensor state_dict\['net\.prior_global_orient'\] holds 1 non-finite value\(s\) \(NaN\) of 6",
    ),
    "wrong_shape": (
        lambda sd: sd.update({"net.prior_global_orient": torch.zeros(3, 3)}),
        r"tensor state_dict\['net\.prior_global_orient'\] has shape float32 \(3, 3\): "
        r"expected float32 \(2, 3\)",
    ),
    "wrong_dtype": (
        lambda sd: sd.update({"net.prior_global_orient": sd["net.prior_global_orient"].double()}),
        r"tensor state_dict\['net\.prior_global_orient'\] has dtype float64 \(2, 3\): "
        r"expected float32 \(2, 3\)",
    ),
}


@pytest.fixture(scope="module")
def good_checkpoint(train_dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``last.ckpt`` of a one-step training run (a complete Lightning checkpoint with optimiser state)."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from hydra.core.hydra_config import HydraConfig
    from omegaconf import open_dict

    from ev2hands.paths import CONF_DIR
    from tests.training.conftest import FAST

    run = tmp_path_factory.mktemp("good_run")
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        overrides = [*FAST, f"data.root={train_dataset}", "trainer.max_steps=1", "test=false"]
        cfg = compose(config_name="train", return_hydra_config=True, overrides=overrides)
    with open_dict(cfg):
        cfg.hydra.runtime.output_dir = str(run)
        cfg.hydra.job.num = 0
    HydraConfig.instance().set_config(cfg)
    train(cfg)
    GlobalHydra.instance().clear()
    return run / "checkpoints" / "last.ckpt"


def _hostile(good: Path, kind: str, directory: Path) -> Path:
    checkpoint = torch.load(good, weights_only=True)
    HOSTILE[kind][0](checkpoint["state_dict"])
    path = directory / f"{kind}.ckpt"
    torch.save(checkpoint, path)
    return path


def _assert_names_file_and_tensor(message: str, path: Path, kind: str) -> None:
    import re

    assert str(path) in message, message
    assert re.search(HOSTILE[kind][1], message), message
    assert "prior_global_orient" in message or kind == "all_nan", message


def test_good_checkpoint_loads_everywhere(good_checkpoint: Path) -> None:
    loaded = load_network(good_checkpoint)
    assert all(torch.isfinite(v).all() for v in loaded.net.state_dict().values() if v.is_floating_point())


@pytest.mark.parametrize("kind", list(HOSTILE))
def test_predict_refuses(kind: str, good_checkpoint: Path, tmp_path: Path) -> None:
    from ev2hands.events.readers import write_events
    from ev2hands.predict import Tracker, track_recording
    from tests.predict.conftest import make_stream

    bad = _hostile(good_checkpoint, kind, tmp_path)
    with pytest.raises(CheckpointError) as info:
        Tracker.from_checkpoint(bad)
    _assert_names_file_and_tensor(str(info.value), bad, kind)
    recording = tmp_path / "rec.h5"
    write_events(recording, make_stream(duration_us=4000, rate_per_ms=500))
    with pytest.raises(CheckpointError) as info:
        track_recording(recording, bad, tmp_path / "out", video=None, progress=False)
    _assert_names_file_and_tensor(str(info.value), bad, kind)
    assert not (tmp_path / "out" / "predictions.npz").exists()


@pytest.mark.parametrize("kind", list(HOSTILE))
def test_evaluate_refuses(kind: str, good_checkpoint: Path, compose_train, train_dataset, tmp_path) -> None:
    bad = _hostile(good_checkpoint, kind, tmp_path)
    out = tmp_path / "eval"
    cfg = compose_train(f"data.root={train_dataset}", f"ckpt_path={bad}", f"output_dir={out}",
                        "trainer.enable_progress_bar=false", config="eval", fast=False)  # fmt: skip
    with pytest.raises(CheckpointError) as info:
        evaluate(cfg)
    _assert_names_file_and_tensor(str(info.value), bad, kind)
    assert not (out / "metrics.json").exists()


@pytest.mark.parametrize("kind", list(HOSTILE))
def test_init_from_refuses(kind: str, good_checkpoint: Path, compose_train, train_dataset, tmp_path) -> None:
    bad = _hostile(good_checkpoint, kind, tmp_path)
    cfg = compose_train(f"data.root={train_dataset}", f"init_from={bad}", "trainer.max_steps=1",
                        output=tmp_path / "run")  # fmt: skip
    with pytest.raises(CheckpointError) as info:
        train(cfg)
    _assert_names_file_and_tensor(str(info.value), bad, kind)
    assert not (tmp_path / "run" / "checkpoints").exists()


def test_init_from_non_strict_still_refuses_non_finite(
    good_checkpoint, compose_train, train_dataset, tmp_path
):
    bad = _hostile(good_checkpoint, "one_nan", tmp_path)
    cfg = compose_train(f"data.root={train_dataset}", f"init_from={bad}", "strict_init=false",
                        "trainer.max_steps=1", output=tmp_path / "run")  # fmt: skip
    with pytest.raises(CheckpointError, match=r"prior_global_orient'\] holds 1 non-finite"):
        train(cfg)


@pytest.mark.parametrize("kind", list(HOSTILE))
def test_resume_refuses(kind: str, good_checkpoint: Path, compose_train, train_dataset, tmp_path) -> None:
    bad = _hostile(good_checkpoint, kind, tmp_path)
    cfg = compose_train(f"data.root={train_dataset}", f"ckpt_path={bad}", "trainer.max_steps=2",
                        output=tmp_path / "run")  # fmt: skip
    with pytest.raises(CheckpointError) as info:
        train(cfg)
    _assert_names_file_and_tensor(str(info.value), bad, kind)
    assert not (tmp_path / "run" / "checkpoints").exists()


def test_resume_refuses_non_finite_optimizer_state(good_checkpoint, compose_train, train_dataset, tmp_path):
    checkpoint = torch.load(good_checkpoint, weights_only=True)
    state = checkpoint["optimizer_states"][0]["state"]
    first = next(iter(state))
    state[first]["exp_avg"].fill_(float("inf"))
    bad = tmp_path / "adam_inf.ckpt"
    torch.save(checkpoint, bad)
    cfg = compose_train(f"data.root={train_dataset}", f"ckpt_path={bad}", "trainer.max_steps=2",
                        output=tmp_path / "run")  # fmt: skip
    with pytest.raises(CheckpointError, match=rf"optimizer_states\[0\]\['state'\]\[{first}\]\['exp_avg'\]"):
        train(cfg)


def test_evaluate_names_file_and_field_of_an_unknown_network(good_checkpoint, compose_train, train_dataset,
                                                              tmp_path) -> None:  # fmt: skip
    checkpoint = torch.load(good_checkpoint, weights_only=True)
    checkpoint["hyper_parameters"]["net"]["name"] = "os.system"
    bad = tmp_path / "os_system.ckpt"
    torch.save(checkpoint, bad)
    cfg = compose_train(f"data.root={train_dataset}", f"ckpt_path={bad}", f"output_dir={tmp_path / 'e'}",
                        config="eval", fast=False)  # fmt: skip
    with pytest.raises(CheckpointError) as info:
        evaluate(cfg)
    message = str(info.value)
    assert str(bad) in message and "'hyper_parameters.net.name'" in message
    assert "unknown network name 'os.system'" in message


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("loss", None, r"field 'hyper_parameters\.loss' does not describe the losses \(.*no_such_argument"),
        ("optimizer", ["adam"], r"field 'hyper_parameters\.optimizer' is list: expected a mapping"),
        (
            "presence_threshold",
            "high",
            r"field 'hyper_parameters\.presence_threshold' is str: expected a number",
        ),
    ],
)
def test_evaluate_names_file_and_field_of_bad_hyper_parameters(
    field, value, message, good_checkpoint, compose_train, train_dataset, tmp_path
) -> None:
    checkpoint = torch.load(good_checkpoint, weights_only=True)
    if value is None:
        checkpoint["hyper_parameters"]["loss"]["no_such_argument"] = 1
    else:
        checkpoint["hyper_parameters"][field] = value
    bad = tmp_path / f"{field}.ckpt"
    torch.save(checkpoint, bad)
    cfg = compose_train(f"data.root={train_dataset}", f"ckpt_path={bad}", f"output_dir={tmp_path / 'e'}",
                        config="eval", fast=False)  # fmt: skip
    with pytest.raises(CheckpointError, match=rf"{field}\.ckpt: {message}"):
        evaluate(cfg)


def test_resumed_run_never_tests_another_runs_best_checkpoint(
    good_checkpoint: Path, compose_train, train_dataset, tmp_path, monkeypatch
) -> None:
    """A resumed checkpoint whose ModelCheckpoint state points at another run's best.ckpt: the test phase
    loads the final weights (or a checkpoint of this run), never that file."""
    import lightning

    other = tmp_path / "other" / "checkpoints" / "best.ckpt"
    other.parent.mkdir(parents=True)
    torch.save(torch.load(good_checkpoint, weights_only=True), other)
    checkpoint = torch.load(good_checkpoint, weights_only=True)
    redirected = 0
    for state in checkpoint["callbacks"].values():
        if "best_model_path" in state:
            state["best_model_path"] = str(other)
            state["dirpath"] = str(tmp_path / "resumed" / "checkpoints")
            redirected += 1
    assert redirected == 2  # best (model_checkpoint) and last (last_checkpoint)
    edited = tmp_path / "edited.ckpt"
    torch.save(checkpoint, edited)

    tested: list[object] = []
    original = lightning.Trainer.test

    def spy(self, *args, **kwargs):
        tested.append(kwargs.get("ckpt_path"))
        return original(self, *args, **kwargs)

    monkeypatch.setattr(lightning.Trainer, "test", spy)
    # max_steps equal to the checkpoint's step: fit resumes and ends at once, the callback keeps the
    # best_model_path it was given
    cfg = compose_train(f"data.root={train_dataset}", f"ckpt_path={edited}", "trainer.max_steps=1",
                        output=tmp_path / "resumed")  # fmt: skip
    metrics = train(cfg)
    assert len(tested) == 1
    assert tested[0] is None or Path(str(tested[0])).resolve().parent == (
        tmp_path / "resumed" / "checkpoints"
    )
    assert str(other) not in str(tested[0]) and str(other) != metrics["best_checkpoint"]


def test_non_finite_predictions_of_a_present_hand_blame_the_network() -> None:
    """A network whose outputs overflow (finite weights): the evaluation says so instead of the metric's
    "mark missing hands with present=False" advice about ground truth."""
    from ev2hands.training.evaluation import NonFinitePredictionError, PredictionRecorder

    recorder = PredictionRecorder()
    joints = torch.zeros(4, 2, 21, 3) + 0.5
    joints[2, 1, 7] = float("inf")
    present = torch.ones(4, 2, dtype=torch.bool)
    recorder.update({"joints": joints}, {"joints": torch.zeros(4, 2, 21, 3) + 0.5, "present": present}, 0.5)
    with pytest.raises(NonFinitePredictionError, match=r"1 of 4 windows \(first: window 2, right hand\)"):
        recorder.compute()
    recorder.reset()
    present[2, 1] = False
    recorder.update({"joints": joints}, {"joints": torch.zeros(4, 2, 21, 3) + 0.5, "present": present}, 0.5)
    assert recorder.compute()["mpjpe_mm"] == pytest.approx(0.0)


def test_state_dict_keys_that_are_not_names_are_refused(good_checkpoint: Path, tmp_path: Path) -> None:
    checkpoint = torch.load(good_checkpoint, weights_only=True)
    checkpoint["state_dict"][None] = torch.zeros(1)
    bad = tmp_path / "none_key.ckpt"
    torch.save(checkpoint, bad)
    with pytest.raises(CheckpointError, match=r"none_key\.ckpt: field 'state_dict' has the key None"):
        load_network(bad)
