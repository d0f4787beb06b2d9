"""Chumpy-free MANO loader on the stand-in written in MANO's chumpy-style format."""

from __future__ import annotations

import pickle
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch

from ev2hands.hands import load_hand_model, mano_io
from ev2hands.hands.mano_io import (
    fix_left_shapedirs,
    load_mano_params,
    read_mano_pickle,
    validate_mano_params,
)
from ev2hands.hands.standin import standin_params, write_standin_pickle

KEYS = (
    "v_template",
    "f",
    "shapedirs",
    "posedirs",
    "J_regressor",
    "weights",
    "hands_components",
    "hands_mean",
)


def test_chumpy_is_not_needed(chumpy_mano_dir: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # Make chumpy unimportable even where it happens to be installed.
    for name in ("chumpy", "chumpy.ch", "chumpy.reordering"):
        monkeypatch.setitem(sys.modules, name, None)
    payload = (chumpy_mano_dir / "MANO_RIGHT.pkl").read_bytes()
    with pytest.raises(ImportError):
        pickle.loads(payload, encoding="latin1")  # the file really references chumpy classes
    raw = read_mano_pickle(chumpy_mano_dir / "MANO_RIGHT.pkl")
    assert isinstance(raw["J_regressor"], np.ndarray) and raw["shapedirs"].shape == (778, 3, 10)
    assert isinstance(raw["v_template"], np.ndarray) and raw["v_template"].shape == (778, 3)
    model = load_hand_model("right", chumpy_mano_dir)
    assert model.name == "mano" and model().vertices.shape == (1, 778, 3)


@pytest.mark.parametrize("side", ["right", "left"])
def test_loaded_values_equal_the_standin(chumpy_mano_dir: Path, side: str) -> None:
    params = load_mano_params(side, chumpy_mano_dir)
    ref = standin_params(side)
    for key in KEYS:
        np.testing.assert_array_equal(
            np.asarray(params[key], dtype=np.float64), np.asarray(ref[key], np.float64)
        )
    if side == "left":
        assert bool(params["left_shapedirs_fixed"])  # the bug written into the file was detected and fixed


def test_left_raw_file_has_the_bug_and_fixed_file_is_not_flipped(
    chumpy_mano_dir: Path, tmp_path: Path
) -> None:
    raw_left = read_mano_pickle(chumpy_mano_dir / "MANO_LEFT.pkl")["shapedirs"]
    np.testing.assert_array_equal(raw_left, standin_params("right")["shapedirs"])
    for side in ("right", "left"):
        write_standin_pickle(tmp_path, side, left_shapedirs_bug=False)
    params = load_mano_params("left", tmp_path)
    assert not bool(params["left_shapedirs_fixed"])
    np.testing.assert_array_equal(params["shapedirs"], standin_params("left")["shapedirs"])
    fixed, flipped = fix_left_shapedirs(params["shapedirs"], standin_params("right")["shapedirs"])
    assert not flipped and fixed is params["shapedirs"]


def test_left_without_right_file_warns_and_keeps_stored_values(chumpy_mano_dir: Path, tmp_path: Path) -> None:
    (tmp_path / "MANO_LEFT.pkl").write_bytes((chumpy_mano_dir / "MANO_LEFT.pkl").read_bytes())
    with pytest.warns(UserWarning, match="MANO_RIGHT.pkl not found"):
        params = load_mano_params("left", tmp_path)
    assert not bool(params["left_shapedirs_fixed"])
    np.testing.assert_array_equal(params["shapedirs"], standin_params("right")["shapedirs"])


def test_cache_is_written_validated_and_reused(chumpy_mano_dir: Path, tmp_path: Path, monkeypatch) -> None:
    cache = tmp_path / "c"
    first = load_mano_params("left", chumpy_mano_dir, cache_dir=cache)
    files = sorted(cache.glob("mano_left_*.npz"))
    assert len(files) == 1 and not list(cache.glob("*.tmp*"))
    with np.load(files[0], allow_pickle=False) as npz:
        assert set(KEYS) <= set(npz.files)

    def boom(path):
        raise AssertionError("pickle re-read despite cache")

    monkeypatch.setattr(mano_io, "read_mano_pickle", boom)
    second = load_mano_params("left", chumpy_mano_dir, cache_dir=cache)
    for key in KEYS:
        np.testing.assert_array_equal(first[key], second[key])
    assert bool(second["left_shapedirs_fixed"])


def _only_cache_file(cache: Path) -> Path:
    files = sorted(cache.glob("mano_*.npz"))
    assert len(files) == 1, files
    return files[0]


@pytest.mark.parametrize("damage", ["truncated", "empty", "garbage", "zip_header_only", "wrong_shape"])
def test_damaged_cache_is_rebuilt_with_a_warning(chumpy_mano_dir: Path, tmp_path: Path, damage: str) -> None:
    cache = tmp_path / "c"
    good = load_mano_params("left", chumpy_mano_dir, cache_dir=cache)
    path = _only_cache_file(cache)
    intact = path.read_bytes()
    if damage == "wrong_shape":
        with np.load(path, allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
        arrays["v_template"] = arrays["v_template"][:-1]
        np.savez(path, **arrays)
    else:
        payload = {
            "truncated": intact[: len(intact) // 2],
            "empty": b"",
            "garbage": b"not a cache",
            "zip_header_only": b"PK\x03\x04" + bytes(64),
        }[damage]
        path.write_bytes(payload)
    with pytest.warns(UserWarning, match=r"ignoring damaged MANO cache .*mano_left_.*\.npz"):
        rebuilt = load_mano_params("left", chumpy_mano_dir, cache_dir=cache)
    for key in KEYS:
        np.testing.assert_array_equal(rebuilt[key], good[key])
    assert bool(rebuilt["left_shapedirs_fixed"])
    assert _only_cache_file(cache) == path and path.read_bytes() == intact  # rewritten in place
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_mano_params("left", chumpy_mano_dir, cache_dir=cache)  # the rewritten cache reads cleanly


def test_left_cache_without_fix_flag_is_rebuilt(chumpy_mano_dir: Path, tmp_path: Path) -> None:
    cache = tmp_path / "c"
    load_mano_params("left", chumpy_mano_dir, cache_dir=cache)
    path = _only_cache_file(cache)
    with np.load(path, allow_pickle=False) as npz:
        arrays = {k: npz[k] for k in npz.files if k != "left_shapedirs_fixed"}
    np.savez(path, **arrays)
    with pytest.warns(UserWarning, match="left_shapedirs_fixed"):
        assert bool(load_mano_params("left", chumpy_mano_dir, cache_dir=cache)["left_shapedirs_fixed"])


def test_edited_pickle_gets_a_new_cache_entry(tmp_path: Path) -> None:
    models, cache = tmp_path / "models", tmp_path / "c"
    models.mkdir()
    write_standin_pickle(models, "right")
    first = load_mano_params("right", models, cache_dir=cache)
    old_cache = _only_cache_file(cache)
    edited = standin_params("right")
    edited["v_template"] = edited["v_template"] + 0.01
    (models / "MANO_RIGHT.pkl").write_bytes(pickle.dumps(edited, protocol=2))
    second = load_mano_params("right", models, cache_dir=cache)
    np.testing.assert_allclose(second["v_template"], first["v_template"] + 0.01)  # not the stale cache
    assert len(list(cache.glob("mano_right_*.npz"))) == 2 and old_cache.is_file()
    # Adding MANO_RIGHT.pkl next to a lone left file changes the left key too (the fix can now be checked).
    lone = tmp_path / "lone"
    lone.mkdir()
    write_standin_pickle(lone, "left")
    with pytest.warns(UserWarning, match="MANO_RIGHT.pkl not found"):
        assert not bool(load_mano_params("left", lone, cache_dir=cache)["left_shapedirs_fixed"])
    write_standin_pickle(lone, "right")
    assert bool(load_mano_params("left", lone, cache_dir=cache)["left_shapedirs_fixed"])


def test_cache_disabled_writes_nothing(chumpy_mano_dir: Path, tmp_path: Path) -> None:
    load_mano_params("right", chumpy_mano_dir, cache=False, cache_dir=tmp_path / "c")
    assert not (tmp_path / "c").exists()


def test_layer_from_model_path_and_env_var(chumpy_mano_dir: Path, monkeypatch) -> None:
    ref = load_hand_model("right", "standin", dtype=torch.float64)
    from_dir = load_hand_model("right", chumpy_mano_dir, dtype=torch.float64)
    monkeypatch.setenv("EV2HANDS_MANO_DIR", str(chumpy_mano_dir))
    from_env = load_hand_model("right", dtype=torch.float64)
    assert from_dir.name == from_env.name == "mano"
    pose = torch.randn(2, 6, dtype=torch.float64)
    torch.testing.assert_close(from_env(hand_pose=pose).skeleton_joints, ref(hand_pose=pose).skeleton_joints)
    torch.testing.assert_close(from_dir(hand_pose=pose).vertices, ref(hand_pose=pose).vertices)


# ---- bad files -------------------------------------------------------------------------------------------


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match=r"MANO_RIGHT\.pkl"):
        load_mano_params("right", tmp_path)
    with pytest.raises(FileNotFoundError, match=r"MANO_LEFT\.pkl"):
        load_hand_model("left", tmp_path)


def test_file_path_form_and_side_mismatch(chumpy_mano_dir: Path) -> None:
    from_file = load_hand_model("right", chumpy_mano_dir / "MANO_RIGHT.pkl", dtype=torch.float64)
    np.testing.assert_array_equal(from_file.v_template.numpy(), standin_params("right")["v_template"])
    with pytest.raises(ValueError, match=r"MANO_RIGHT\.pkl is the right-hand file but side='left'"):
        load_hand_model("left", chumpy_mano_dir / "MANO_RIGHT.pkl")


def test_pickle_that_is_not_a_dict_or_holds_unknown_chumpy(tmp_path: Path) -> None:
    path = tmp_path / "MANO_RIGHT.pkl"
    path.write_bytes(pickle.dumps([1, 2, 3], protocol=2))
    with pytest.raises(ValueError, match=r"MANO_RIGHT.pkl: expected a pickled dict of MANO arrays, got list"):
        read_mano_pickle(path)
    # A chumpy node we cannot evaluate without chumpy (a product): refused, naming the key.
    payload = (
        b"\x80\x02}q\x00X\n\x00\x00\x00v_templateq\x01cchumpy.ch_ops\nmultiply\nq\x02)\x81q\x03}"
        b"q\x04X\x01\x00\x00\x00bq\x05K\x02sbs."
    )
    path.write_bytes(payload)
    with pytest.raises(ValueError, match=r"key 'v_template' holds an unsupported chumpy multiply object"):
        read_mano_pickle(path)


def test_corrupt_pickle(tmp_path: Path) -> None:
    (tmp_path / "MANO_RIGHT.pkl").write_bytes(b"\x80\x02}q\x00(X\x01\x00\x00")
    with pytest.raises(ValueError, match=r"MANO_RIGHT.pkl: not a readable MANO pickle"):
        load_mano_params("right", tmp_path)


def test_foreign_globals_are_refused(tmp_path: Path) -> None:
    class Evil:
        def __reduce__(self):
            return (print, ("pwned",))

    (tmp_path / "MANO_RIGHT.pkl").write_bytes(pickle.dumps({"v_template": Evil()}, protocol=2))
    with pytest.raises(ValueError, match=r"MANO_RIGHT.pkl: refused global '(__builtin__|builtins)\.print'"):
        read_mano_pickle(tmp_path / "MANO_RIGHT.pkl")


def test_missing_key(tmp_path: Path) -> None:
    data = standin_params("right")
    del data["posedirs"]
    (tmp_path / "MANO_RIGHT.pkl").write_bytes(pickle.dumps(data, protocol=2))
    with pytest.raises(ValueError, match=r"MANO_RIGHT.pkl: missing MANO key\(s\) \['posedirs'\]"):
        load_hand_model("right", tmp_path)


@pytest.mark.parametrize(
    ("key", "value", "message"),
    [
        ("v_template", np.zeros((777, 3)), r"'v_template' has shape \(777, 3\), expected \(778, 3\)"),
        (
            "shapedirs",
            np.zeros((778, 3, 5)),
            r"'shapedirs' has shape \(778, 3, 5\), expected \(778, 3, '≥10'\)",
        ),
        ("weights", np.full((778, 16), 0.5), r"rows of 'weights' must sum to 1"),
        ("kintree_table", np.zeros((2, 16), np.int64), r"kintree_table parents"),
        ("hands_mean", np.full(45, np.nan), r"'hands_mean' contains NaN"),
        ("f", np.full((1538, 3), 778), r"'f' indexes vertices outside 0\.\.777"),
        ("hands_components", np.zeros((45, 45)), r"'hands_components' is singular"),
        ("posedirs", np.zeros((778, 3, 135), dtype=object), r"'posedirs' has non-numeric dtype object"),
    ],
)
def test_invalid_contents(key: str, value: np.ndarray, message: str) -> None:
    data = standin_params("right")
    data[key] = value
    with pytest.raises(ValueError, match=message):
        validate_mano_params(data, "MANO_RIGHT.pkl")
