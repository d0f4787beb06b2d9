"""Predict refuses the tiny hostile inputs of issue 18 §2/§3 with an error naming the file.

The run happens in a subprocess under a 2 GB address-space limit (a regression fails instead of taking the
machine's memory); the network is the tests' fake, the input goes through predict's own reading path.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import h5py
import numpy as np
import pytest

from tests.events.test_hostile_pickles import shared_list_bomb

REPO = Path(__file__).resolve().parents[2]
LIMIT_BYTES = 2 << 30


def _predict_limited(recording: Path, out: Path) -> subprocess.CompletedProcess:
    code = f"""
        import resource
        resource.setrlimit(resource.RLIMIT_AS, ({LIMIT_BYTES}, {LIMIT_BYTES}))
        from hydra import compose, initialize_config_dir
        from ev2hands.paths import CONF_DIR
        from ev2hands.predict import cli
        from ev2hands.training import checkpoint
        from tests.predict.conftest import FakeNet

        def fake_load(path, map_location="cpu"):
            return checkpoint.LoadedNetwork(FakeNet(), {{"name": "ec", "num_points": 128}}, None, {{}}, path)

        checkpoint.load_network = fake_load
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            cfg = compose(config_name="predict", overrides=["input={recording}", "ckpt_path=x.ckpt",
                          "output_dir={out}", "outputs.video=null", "progress=false"])
        try:
            cli.run(cfg)
        except ValueError as err:
            print("REFUSED", type(err).__name__, err)
    """
    env = dict(os.environ, PYTHONPATH=f"{REPO / 'src'}:{REPO}", OMP_NUM_THREADS="1")
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True,
                          timeout=240, env=env, cwd=REPO)  # fmt: skip


def _external_h5(tmp_path: Path) -> Path:
    secret = tmp_path / "secret.bin"
    secret.write_bytes(bytes(range(256)) * 64)
    path = tmp_path / "rec.h5"
    n = 4096
    with h5py.File(path, "w") as fh:
        g = fh.create_group("events")
        g.attrs["width"], g.attrs["height"] = 346, 260
        g.create_dataset("x", shape=(n,), dtype="<u2", external=[(str(secret), 0, 2 * n)])
        g["y"] = np.zeros(n, np.uint16)
        g["t"] = np.arange(n, dtype=np.int64) * 10
        g["p"] = np.ones(n, np.int8)
    return path


@pytest.mark.parametrize("kind", ["pickle_bomb", "external_hdf5"])
def test_predict_refuses_hostile_inputs(tmp_path: Path, kind: str) -> None:
    if kind == "pickle_bomb":
        recording = tmp_path / "subject_1_event.pickle"
        recording.write_bytes(shared_list_bomb())
        expected = f"REFUSED PickleSizeError {recording}: refused: the pickle expands to more than"
    else:
        recording = _external_h5(tmp_path)
        expected = f"REFUSED UnsafeHDF5Error {recording}: 'events/x' is stored in external file(s)"
    result = _predict_limited(recording, tmp_path / "out")
    assert result.returncode == 0, result.stderr[-3000:]
    assert expected in result.stdout, (result.stdout[-2000:], result.stderr[-2000:])
    assert not (tmp_path / "out" / "predictions.npz").exists()
