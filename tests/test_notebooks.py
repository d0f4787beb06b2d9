"""The notebooks run top to bottom (code cells executed in one namespace, outputs stripped in git)."""

from __future__ import annotations

import json
from pathlib import Path

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))


def test_there_are_notebooks() -> None:
    assert NOTEBOOKS, "notebooks/ holds no notebook"


def test_notebooks_are_stored_without_outputs() -> None:
    for path in NOTEBOOKS:
        cells = json.loads(path.read_text())["cells"]
        for cell in cells:
            if cell["cell_type"] == "code":
                assert cell["outputs"] == [] and cell["execution_count"] is None, f"{path.name} has outputs"


def test_tour_notebook_runs(capsys) -> None:
    path = next(p for p in NOTEBOOKS if p.name == "01_tour.ipynb")
    namespace: dict = {}
    for cell in json.loads(path.read_text())["cells"]:
        if cell["cell_type"] == "code":
            exec(compile("".join(cell["source"]), f"{path.name}", "exec"), namespace)
    printed = capsys.readouterr().out
    assert "vertices (1, 778, 3)" in printed and "cloud (2048, 5)" in printed
    counts = namespace["np"].bincount(namespace["events"]["label"], minlength=3)
    assert counts[1] > 0 and counts[2] > 0  # both hands produced events


def test_ablation_dashboard_notebook_runs(capsys, monkeypatch, tmp_path) -> None:
    monkeypatch.delenv("EV2HANDS_SWEEP", raising=False)
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    path = next(p for p in NOTEBOOKS if p.name == "ablation_dashboard.ipynb")
    namespace: dict = {}
    for cell in json.loads(path.read_text())["cells"]:
        if cell["cell_type"] == "code":
            exec(compile("".join(cell["source"]), f"{path.name}", "exec"), namespace)
    printed = capsys.readouterr().out
    assert "3 runs: ablation_lnes, ablation_ec, ablation_seg" in printed and "Event Cloud (EC)" in printed
    assert "curves: {'r_pck': 3, 'rr_pck': 3}" in printed and "report.html" in printed
    assert (namespace["out"].out_dir / "report.html").stat().st_size > 10_000
