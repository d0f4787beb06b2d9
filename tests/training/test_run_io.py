"""A run resumed from last.ckpt after a kill keeps its metrics history; checkpoints never go through the
system temp folder (issue 18 §5)."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
from pathlib import Path

import lightning as L
import pytest

from ev2hands.training.run import train
from ev2hands.training.run_io import REPLACED_NAME, AtomicCheckpointIO, HistoryCSVLogger

REPO = Path(__file__).resolve().parents[2]


class DieAtStep(L.Callback):
    """Stand-in for a kill: raises once the trainer reached ``step`` (metrics flushed, no checkpoint)."""

    def __init__(self, step: int) -> None:
        self.step = step

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx) -> None:
        if trainer.global_step >= self.step:
            raise RuntimeError(f"killed at step {trainer.global_step}")


class SigkillAtStep(DieAtStep):
    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx) -> None:
        if trainer.global_step >= self.step:
            os.kill(os.getpid(), signal.SIGKILL)


COMMON = ["logger=csv", "++logger.csv.flush_logs_every_n_steps=1", "trainer.log_every_n_steps=1",
          "trainer.max_epochs=-1", "trainer.val_check_interval=null", "trainer.check_val_every_n_epoch=null",
          "trainer.limit_val_batches=0", "callbacks.model_checkpoint.monitor=null",
          "++callbacks.model_checkpoint.every_n_train_steps=4",
          "++callbacks.last_checkpoint.every_n_train_steps=4", "test=false",
          "model.scheduler.name=none"]  # fmt: skip


def _steps(path: Path) -> list[int]:
    with open(path, newline="") as fh:
        return sorted({int(r["step"]) for r in csv.DictReader(fh) if r.get("train/loss")})


def _check_history(run: Path) -> None:
    metrics = run / "csv" / "metrics.csv"
    steps = _steps(metrics)
    # before: the resumed file started at step 4 (steps 0-3 deleted, only a Lightning warning)
    assert steps == list(range(10)), steps
    replaced = _steps(run / "csv" / REPLACED_NAME)
    assert replaced == [4, 5, 6], replaced  # the killed run's rows after its last checkpoint
    assert not [p for p in (run / "checkpoints").iterdir() if p.name.startswith(".")]


def test_resume_after_a_crash_keeps_the_metrics_history(compose_train, train_dataset, tmp_path) -> None:
    run = tmp_path / "run"
    common = [f"data.root={train_dataset}", *COMMON]
    die = ["+callbacks.die._target_=tests.training.test_run_io.DieAtStep", "+callbacks.die.step=7"]
    with pytest.raises(RuntimeError, match="killed at step 7"):
        train(compose_train(*common, "trainer.max_steps=20", *die, output=run))
    assert _steps(run / "csv" / "metrics.csv") == list(range(7))
    last = run / "checkpoints" / "last.ckpt"
    assert last.is_file(), sorted(p.name for p in (run / "checkpoints").iterdir())
    train(compose_train(*common, "trainer.max_steps=10", f"ckpt_path={last}", output=run))
    _check_history(run)


@pytest.mark.slow
def test_resume_after_sigkill_keeps_the_metrics_history(train_dataset, tmp_path) -> None:
    run = tmp_path / "run"
    fast = ["trainer=cpu", "data.num_workers=0", "data.batch_size=2", "representation.num_points=128",
            "trainer.enable_progress_bar=false", "trainer.enable_model_summary=false", "prior_samples=16",
            f"data.root={train_dataset}", f"hydra.run.dir={run}", *COMMON]  # fmt: skip
    kill = ["+callbacks.die._target_=tests.training.test_run_io.SigkillAtStep", "+callbacks.die.step=7"]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO / "src"), str(REPO)])}
    cmd = [sys.executable, "-m", "ev2hands"]
    killed = subprocess.run(
        [*cmd, *fast, "trainer.max_steps=20", *kill], cwd=REPO, env=env, capture_output=True
    )
    assert killed.returncode == -signal.SIGKILL, killed.stderr.decode()[-3000:]
    assert _steps(run / "csv" / "metrics.csv") == list(range(7))
    resumed = subprocess.run(
        [*cmd, *fast, "trainer.max_steps=10", f"ckpt_path={run / 'checkpoints' / 'last.ckpt'}"],
        cwd=REPO, env=env, capture_output=True,
    )  # fmt: skip
    assert resumed.returncode == 0, resumed.stderr.decode()[-3000:]
    _check_history(run)


def test_a_line_cut_by_a_kill_is_dropped_and_new_columns_keep_old_rows(tmp_path) -> None:
    folder = tmp_path / "csv"
    folder.mkdir()
    (folder / "metrics.csv").write_text("step,train/loss\n0,1.0\n1,0.9\n2,0.")  # cut mid-line
    logger = HistoryCSVLogger(tmp_path, name="csv", version="")
    logger.log_metrics({"train/loss": 0.8}, step=2)
    logger.save()
    logger.log_metrics({"val/r_auc": 0.5}, step=3)  # a new column: the file is rewritten with old rows
    logger.save()
    with open(folder / "metrics.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [(r["step"], r["train/loss"], r["val/r_auc"]) for r in rows] == [
        ("0", "1.0", ""), ("1", "0.9", ""), ("2", "0.8", ""), ("3", "", "0.5"),
    ]  # fmt: skip
    assert not (folder / REPLACED_NAME).exists()


def test_checkpoints_never_go_through_the_system_temp_folder(tmp_path, monkeypatch) -> None:
    import tempfile

    import torch

    made: list[str] = []
    real_mkstemp = tempfile.mkstemp

    def recording_mkstemp(*args, **kwargs):
        fd, name = real_mkstemp(*args, **kwargs)
        made.append(name)
        return fd, name

    monkeypatch.setattr(tempfile, "mkstemp", recording_mkstemp)
    target = tmp_path / "checkpoints" / "last.ckpt"
    stale = target.with_name(".last.ckpt.999999999-0123abcd.tmp.ckpt")  # a killed save (no such pid)
    stale.parent.mkdir()
    stale.write_bytes(b"half")
    trainer = L.Trainer(
        max_steps=1, logger=False, enable_checkpointing=False, enable_progress_bar=False,
        enable_model_summary=False, plugins=[AtomicCheckpointIO()], default_root_dir=tmp_path,
    )  # fmt: skip
    model = _TinyModule()
    trainer.fit(
        model, torch.utils.data.DataLoader(torch.utils.data.TensorDataset(torch.ones(4, 2)), batch_size=2)
    )
    trainer.save_checkpoint(target)
    assert made == [] and target.is_file() and not stale.exists()
    assert torch.load(target, weights_only=False)["global_step"] == 1
    default = L.Trainer(max_steps=1, logger=False, enable_checkpointing=False, enable_progress_bar=False,
                        enable_model_summary=False, default_root_dir=tmp_path)  # fmt: skip
    default.fit(_TinyModule(), torch.utils.data.DataLoader(torch.utils.data.TensorDataset(torch.ones(4, 2))))
    default.save_checkpoint(tmp_path / "default.ckpt")
    assert made and all(Path(m).parent == Path(tempfile.gettempdir()) for m in made)  # what the default does


class _TinyModule(L.LightningModule):
    def __init__(self) -> None:
        super().__init__()
        import torch

        self.layer = torch.nn.Linear(2, 1)

    def training_step(self, batch, batch_idx):
        return self.layer(batch[0]).sum()

    def configure_optimizers(self):
        import torch

        return torch.optim.SGD(self.parameters(), lr=0.1)
