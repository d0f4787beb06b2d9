"""The report's inputs are untrusted (issue 18 §6): a truncated or garbage ``test_predictions.npz``, a
``metrics.json`` nested 200,000 deep, an npz member declaring 1e10 rows, a length mismatch and NaN
predictions each give one clear error naming the file and the field, from the API and the CLI."""

from __future__ import annotations

import io
import zipfile
from pathlib import Path

import numpy as np
import pytest

from ev2hands.report import build_report
from ev2hands.report.__main__ import main

from .conftest import predictions

RUN = "0_ablation_ec"


def _npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def _expect_error(sweep: Path, pattern: str, capsys: pytest.CaptureFixture[str]) -> None:
    """``build_report`` raises ``ValueError`` matching ``pattern``; the CLI prints it on one line, exit 2."""
    with pytest.raises(ValueError, match=pattern):
        build_report(sweep)
    capsys.readouterr()
    assert main([str(sweep), "--out", str(sweep / "rep")]) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert lines[0].startswith("ev2hands.report: error: ") and "Traceback" not in captured.err, captured.err
    import re

    assert re.search(pattern, lines[0]), lines[0]
    assert not (sweep / "rep" / "report.html").exists()


@pytest.mark.parametrize("damage", ["truncated", "garbage"])
def test_truncated_or_garbage_predictions(damage: str, sweep: Path, capsys) -> None:
    target = sweep / RUN / "test_predictions.npz"
    content = target.read_bytes()
    target.write_bytes(content[: len(content) // 2] if damage == "truncated" else b"\x00garbage" * 100)
    _expect_error(sweep, rf"{RUN}/test_predictions\.npz: not a readable", capsys)


def test_metrics_json_nested_200000_deep(sweep: Path, capsys) -> None:
    depth = 200_000
    (sweep / RUN / "metrics.json").write_text('{"a": ' * depth + "1" + "}" * depth)
    _expect_error(sweep, rf"{RUN}/metrics\.json: not readable JSON \(nested too deeply", capsys)


def test_oversized_json_is_refused_unread(sweep: Path, capsys, monkeypatch) -> None:
    from ev2hands.report import runs

    monkeypatch.setattr(runs, "MAX_JSON_BYTES", 250)
    (sweep / RUN / "metrics.json").write_text('{"test/r_auc": 0.5, "pad": "' + "x" * 300 + '"}')
    _expect_error(sweep, rf"{RUN}/metrics\.json: not readable JSON \(3\d\d bytes, more than the 250", capsys)


def test_npz_member_declaring_1e10_rows(sweep: Path, capsys) -> None:
    """The header of ``pred_joints.npy`` declares (1e10, 2, 21, 3) float64 (9.17 TiB); 1 kB follows."""
    good = predictions(0, 10.0)
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        header, {"descr": "<f8", "fortran_order": False, "shape": (10**10, 2, 21, 3)}
    )
    target = sweep / RUN / "test_predictions.npz"
    with zipfile.ZipFile(target, "w") as archive:
        archive.writestr("pred_joints.npy", header.getvalue() + bytes(1024))
        for key in ("gt_joints", "present", "action"):
            member = io.BytesIO()
            np.save(member, good[key])
            archive.writestr(f"{key}.npy", member.getvalue())
    _expect_error(
        sweep, rf"{RUN}/test_predictions\.npz \[member pred_joints\.npy\]: the file is truncated", capsys
    )


@pytest.mark.parametrize("key", ["pred_joints", "present", "action"])
def test_length_mismatch_names_the_file_and_the_array(key: str, sweep: Path, capsys) -> None:
    arrays = predictions(0, 10.0)
    arrays[key] = arrays[key][:-7]
    (sweep / RUN / "test_predictions.npz").write_bytes(_npz_bytes(arrays))
    _expect_error(sweep, rf"{RUN}/test_predictions\.npz: '{key}' has shape .*expected \(60", capsys)


@pytest.mark.parametrize("key", ["pred_joints", "gt_joints"])
def test_nan_joints_of_a_present_hand_name_the_file(key: str, sweep: Path, capsys) -> None:
    arrays = predictions(0, 10.0)
    arrays[key][5, 1, 3, 0] = np.nan
    (sweep / RUN / "test_predictions.npz").write_bytes(_npz_bytes(arrays))
    _expect_error(
        sweep, rf"{RUN}/test_predictions\.npz: '{key}' holds non-finite joints .*window 5, right hand", capsys
    )


def test_nan_joints_of_an_absent_hand_are_fine(sweep: Path) -> None:
    arrays = predictions(0, 10.0)
    arrays["pred_joints"][5, 1] = np.nan
    arrays["present"][5, 1] = False
    (sweep / RUN / "test_predictions.npz").write_bytes(_npz_bytes(arrays))
    out = build_report(sweep)
    assert len(out.runs) == 3 and (out.out_dir / "report.html").is_file()


def test_run_info_fields_of_the_wrong_type(sweep: Path, capsys) -> None:
    (sweep / RUN / "run_info.json").write_text('{"name": "x", "switches": ["ec"]}')
    _expect_error(sweep, rf"{RUN}/run_info\.json: field 'switches' is list: expected a JSON object", capsys)
