"""Chumpy-free loading of genuine MANO v1.2 pickles (``MANO_RIGHT.pkl`` / ``MANO_LEFT.pkl``).

The released files hold chumpy objects (``chumpy.ch.Ch``, ``chumpy.reordering.Select``) and a scipy
``csc_matrix`` pickled under the pre-1.8 module path ``scipy.sparse.csc``. :func:`read_mano_pickle`
unpickles them with the project's restricted unpickler (:mod:`ev2hands._safe_pickle`, latin1): exact
numpy/container globals, ``csc_matrix``, and inert stubs for chumpy classes that are resolved to numpy, so
chumpy need not be installed; any other global is refused before anything runs.
:func:`load_mano_params` adds the left-hand ``shapedirs`` fix, validation and a validated ``.npz`` cache
(``allow_pickle=False``) keyed by sha256.
"""

from __future__ import annotations

import hashlib
import io
import os
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ev2hands._safe_pickle import RECONSTRUCTOR_GLOBALS, UnsafePickleError, restricted_load
from ev2hands.hands.standin import (
    MANO_PARENTS,
    NUM_FACES,
    NUM_JOINTS,
    NUM_VERTICES,
    atomic_write_bytes,
    check_side,
)

__all__ = [
    "EXPECTED_SHAPES",
    "fix_left_shapedirs",
    "load_mano_params",
    "mano_file",
    "read_mano_pickle",
    "validate_mano_params",
]

#: Required keys and their shapes (``None`` = any length on that axis, at least 10 shape components).
EXPECTED_SHAPES: dict[str, tuple[int | None, ...]] = {
    "v_template": (NUM_VERTICES, 3),
    "f": (NUM_FACES, 3),
    "shapedirs": (NUM_VERTICES, 3, None),
    "posedirs": (NUM_VERTICES, 3, 135),
    "J_regressor": (NUM_JOINTS, NUM_VERTICES),
    "weights": (NUM_VERTICES, NUM_JOINTS),
    "kintree_table": (2, NUM_JOINTS),
    "hands_components": (45, 45),
    "hands_mean": (45,),
}
_CACHE_VERSION = 1
_LEFT_BUG_THRESHOLD = 1.0


class _ChumpyStub:
    """Placeholder for a chumpy object; keeps the pickled state dict in ``state``."""

    chumpy_name = "?"

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self.state: dict[str, Any] = {}

    def __setstate__(self, state: Any) -> None:
        self.state = dict(state) if isinstance(state, Mapping) else {"_raw": state}


_STUBS: dict[str, type[_ChumpyStub]] = {}


def _stub_class(module: str, name: str) -> type[_ChumpyStub]:
    key = f"{module}.{name}"
    if key not in _STUBS:
        _STUBS[key] = type(name, (_ChumpyStub,), {"chumpy_name": name, "__module__": __name__})
    return _STUBS[key]


#: scipy's csc_matrix under the module paths MANO pickles (and newer scipy versions) use.
_SPARSE_PATHS = ("scipy.sparse.csc", "scipy.sparse._csc", "scipy.sparse")


def _mano_globals() -> dict[tuple[str, str], Any]:
    """Extra exact globals of a MANO pickle: Python-2 instance rebuilding and ``csc_matrix``."""
    import scipy.sparse

    extra = dict(RECONSTRUCTOR_GLOBALS)
    extra.update({(module, "csc_matrix"): scipy.sparse.csc_matrix for module in _SPARSE_PATHS})
    return extra


def _chumpy_stub(module: str, name: str) -> type[_ChumpyStub] | None:
    """An inert stand-in class for a chumpy class (``chumpy`` / ``chumpy.<sub>``; names without dots)."""
    if module == "chumpy" or (module.startswith("chumpy.") and module[7:].isidentifier()):
        return _stub_class(module, name)
    return None


#: Most elements a dense matrix of a key outside :data:`EXPECTED_SHAPES` may have (the largest MANO
#: array, ``posedirs``, has 778·3·135 = 315,090; ``hands_coeffs`` 1554·45).
MAX_OTHER_DENSE_ELEMENTS = 1 << 20


def _densify(matrix: Any, key: str, path: Path) -> np.ndarray:
    """A pickled sparse matrix as a dense array, after checking its declared shape against the MANO
    format and its index arrays (scipy's dense conversion trusts both: a 200000² matrix asks for 298 GiB,
    an out-of-range index writes outside the array)."""
    shape = getattr(matrix, "_shape", None)
    if not (isinstance(shape, tuple) and len(shape) == 2 and all(type(n) is int and n >= 0 for n in shape)):
        raise ValueError(f"{path}: key {key!r} holds a sparse matrix with an invalid shape {shape!r:.60}")
    expected = EXPECTED_SHAPES.get(key)
    if expected is not None:
        if len(expected) != 2 or any(e is not None and n != e for n, e in zip(shape, expected, strict=True)):
            want = tuple("any" if e is None else e for e in expected)
            raise ValueError(
                f"{path}: key {key!r} holds a sparse matrix of shape {shape}, expected {want} (not densified)"
            )
    elif shape[0] * shape[1] > MAX_OTHER_DENSE_ELEMENTS:
        raise ValueError(
            f"{path}: key {key!r} holds a sparse matrix of shape {shape} ({shape[0] * shape[1]:,} elements); "
            f"a MANO file holds no array beyond {MAX_OTHER_DENSE_ELEMENTS:,} elements (not densified)"
        )
    try:
        matrix.check_format(full_check=True)
        return np.asarray(matrix.toarray())
    except Exception as exc:  # inconsistent index arrays, wrong dtypes
        raise ValueError(f"{path}: key {key!r} holds an inconsistent sparse matrix ({exc})") from exc


def _resolve(obj: Any, key: str, path: Path) -> Any:
    """Turn chumpy stubs and sparse matrices into numpy arrays (recursively)."""
    if isinstance(obj, _ChumpyStub):
        state = obj.state
        if obj.chumpy_name == "Select" or {"a", "idxs"} <= state.keys():
            base = np.asarray(_resolve(state["a"], key, path))
            shape = state.get("preferred_shape")
            try:
                picked = base.ravel()[np.asarray(state["idxs"], dtype=np.int64)]
                return picked.reshape(tuple(shape)) if shape is not None else picked
            except (IndexError, ValueError, TypeError) as exc:
                raise ValueError(f"{path}: key {key!r} holds an inconsistent chumpy Select ({exc})") from exc
        if "x" in state:
            return np.asarray(_resolve(state["x"], key, path))
        raise ValueError(f"{path}: key {key!r} holds an unsupported chumpy {obj.chumpy_name} object")
    if hasattr(obj, "toarray") and hasattr(obj, "tocsc"):
        return _densify(obj, key, path)
    return obj


def read_mano_pickle(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Unpickle a MANO v1.2 file without chumpy; arrays come back as numpy (no validation)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(
            f"MANO file not found: {path} (expected MANO_RIGHT.pkl / MANO_LEFT.pkl from "
            "https://mano.is.tue.mpg.de)"
        )
    try:
        raw = restricted_load(path, extra_globals=_mano_globals(), resolve=_chumpy_stub)
    except UnsafePickleError:
        raise
    except ValueError as exc:
        raise ValueError(f"{path}: not a readable MANO pickle ({exc})") from exc
    if not isinstance(raw, Mapping):
        raise ValueError(f"{path}: expected a pickled dict of MANO arrays, got {type(raw).__name__}")
    return {str(k): _resolve(v, str(k), path) for k, v in raw.items()}


def validate_mano_params(
    params: Mapping[str, Any], source: str | os.PathLike[str] = "<params>"
) -> dict[str, Any]:
    """Check keys, shapes, finiteness, row sums and the kinematic tree; return clean numpy arrays.

    Raises ``ValueError`` naming ``source``, the key and what was expected.
    """
    missing = [k for k in EXPECTED_SHAPES if k not in params]
    if missing:
        raise ValueError(f"{source}: missing MANO key(s) {missing}; expected keys {sorted(EXPECTED_SHAPES)}")
    out: dict[str, Any] = {}
    for key, shape in EXPECTED_SHAPES.items():
        try:
            arr = np.asarray(params[key])
        except Exception as exc:
            raise ValueError(f"{source}: key {key!r} is not array-like ({exc})") from exc
        ok = arr.ndim == len(shape) and all(e is None or a == e for a, e in zip(arr.shape, shape))
        if key == "shapedirs" and ok:
            ok = arr.shape[2] >= 10
        if not ok:
            want = tuple("≥10" if e is None else e for e in shape)
            raise ValueError(f"{source}: key {key!r} has shape {arr.shape}, expected {want}")
        if not np.issubdtype(arr.dtype, np.number):
            raise ValueError(f"{source}: key {key!r} has non-numeric dtype {arr.dtype}")
        if key in ("f", "kintree_table"):
            out[key] = arr.astype(np.int64)
        else:
            arr = arr.astype(np.float64)
            if not np.isfinite(arr).all():
                raise ValueError(f"{source}: key {key!r} contains NaN or Inf")
            out[key] = arr
    out["shapedirs"] = out["shapedirs"][:, :, :10].copy()
    faces = out["f"]
    if faces.min() < 0 or faces.max() >= NUM_VERTICES:
        raise ValueError(f"{source}: key 'f' indexes vertices outside 0..{NUM_VERTICES - 1}")
    for key in ("weights", "J_regressor"):
        sums = out[key].sum(axis=1)
        if not np.allclose(sums, 1.0, atol=1e-3):
            bad = int(np.argmax(np.abs(sums - 1.0)))
            raise ValueError(f"{source}: rows of {key!r} must sum to 1, row {bad} sums to {sums[bad]:.6f}")
    parents = out["kintree_table"][0].copy()
    parents[parents >= NUM_JOINTS] = -1
    if not np.array_equal(parents, MANO_PARENTS):
        raise ValueError(
            f"{source}: kintree_table parents {parents.tolist()}, expected MANO's {MANO_PARENTS.tolist()}"
        )
    out["kintree_table"][0] = parents
    if np.linalg.cond(out["hands_components"]) > 1e8:
        raise ValueError(f"{source}: key 'hands_components' is singular, expected an invertible 45x45 basis")
    out["J"] = out["J_regressor"] @ out["v_template"]
    return out


def fix_left_shapedirs(left_shapedirs: np.ndarray, right_shapedirs: np.ndarray) -> tuple[np.ndarray, bool]:
    """MANO's left-hand ``shapedirs`` bug: the released left file carries the right hand's directions.

    Flips the x component (``[:, 0, :] *= -1``) only when ``sum|L[:,0,:] − R[:,0,:]| < 1`` (a file that
    is already fixed is left alone). Returns ``(shapedirs, fixed)``.
    """
    diff = float(np.abs(left_shapedirs[:, 0, :10] - right_shapedirs[:, 0, :10]).sum())
    if diff < _LEFT_BUG_THRESHOLD:
        fixed = np.array(left_shapedirs, dtype=np.float64, copy=True)
        fixed[:, 0, :] *= -1.0
        return fixed, True
    return np.asarray(left_shapedirs), False


def mano_file(side: str, model_path: str | os.PathLike[str]) -> Path:
    """``MANO_RIGHT.pkl`` / ``MANO_LEFT.pkl`` inside folder ``model_path`` (or ``model_path`` itself).

    A file named for the other side (``MANO_RIGHT.pkl`` with ``side='left'``) is refused with ``ValueError``.
    """
    check_side(side)
    path = Path(model_path).expanduser()
    if path.is_dir() or path.suffix.lower() != ".pkl":
        path = path / f"MANO_{side.upper()}.pkl"
    other = "left" if side == "right" else "right"
    if path.name.upper() == f"MANO_{other.upper()}.PKL":
        raise ValueError(
            f"model_path {path} is the {other}-hand file but side={side!r}; pass the folder holding "
            f"MANO_RIGHT.pkl and MANO_LEFT.pkl (or MANO_{side.upper()}.pkl itself)"
        )
    if not path.is_file():
        raise FileNotFoundError(
            f"MANO file not found: {path} (set EV2HANDS_MANO_DIR or model_path to the folder "
            f"holding MANO_RIGHT.pkl and MANO_LEFT.pkl)"
        )
    return path


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _default_cache_dir() -> Path:
    from ev2hands.paths import cache_dir

    return cache_dir()


def _write_npz_atomic(path: Path, arrays: Mapping[str, np.ndarray]) -> None:
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    atomic_write_bytes(path, buffer.getvalue())


def _read_cache(cache_path: Path, side: str) -> dict[str, Any] | None:
    """Validated parameters from a cache file, or None (with a warning) when it is damaged or incomplete."""
    try:
        with np.load(cache_path, allow_pickle=False) as npz:
            cached = {k: npz[k] for k in npz.files}
        out = validate_mano_params(cached, cache_path)
        if side == "left":
            if "left_shapedirs_fixed" not in cached:
                raise ValueError("missing key 'left_shapedirs_fixed'")
            out["left_shapedirs_fixed"] = cached["left_shapedirs_fixed"]
        return out
    except Exception as exc:  # truncated zip, foreign file, wrong contents: all mean "rebuild"
        warnings.warn(
            f"ignoring damaged MANO cache {cache_path} ({type(exc).__name__}: {exc}); rebuilding it",
            UserWarning,
            stacklevel=3,
        )
        return None


def load_mano_params(
    side: str,
    model_path: str | os.PathLike[str],
    cache: bool = True,
    cache_dir: str | os.PathLike[str] | None = None,
) -> dict[str, Any]:
    """Validated MANO parameters of ``side`` from a MANO v1.2 pickle, without chumpy.

    ``model_path``: folder with ``MANO_{RIGHT,LEFT}.pkl`` or the file itself. For the left hand the
    ``shapedirs`` fix of :func:`fix_left_shapedirs` needs ``MANO_RIGHT.pkl`` next to the left file; without
    it the left file is used as is and a ``UserWarning`` says so. The result is cached as
    ``mano_<side>_<sha256[:16]>.npz`` (``allow_pickle=False``) in ``cache_dir`` (default
    ``EV2HANDS_CACHE_DIR`` or ``~/.cache/ev2hands``); the key also covers the right file used for the fix,
    so an edited pkl gets a new cache file. A cache file that cannot be read or fails validation is ignored
    with a ``UserWarning`` and rewritten.
    Returns numpy arrays keyed as in the pkl (``f`` and ``kintree_table`` int64, the rest float64,
    ``shapedirs`` cut to 10 components) plus ``left_shapedirs_fixed`` (bool array) for the left hand.
    """
    path = mano_file(side, model_path)
    right_path = path.with_name("MANO_RIGHT.pkl") if side == "left" else None
    has_right = right_path is not None and right_path.is_file()
    key = _sha256(path)
    if has_right:
        key = hashlib.sha256((key + _sha256(right_path)).encode()).hexdigest()  # type: ignore[arg-type]
    cache_path = Path(cache_dir or _default_cache_dir()) / f"mano_{side}_v{_CACHE_VERSION}_{key[:16]}.npz"
    if cache and cache_path.is_file():
        cached = _read_cache(cache_path, side)
        if cached is not None:
            return cached
    params = validate_mano_params(read_mano_pickle(path), path)
    if side == "left":
        if has_right:
            right = validate_mano_params(read_mano_pickle(right_path), right_path)  # type: ignore[arg-type]
            params["shapedirs"], fixed = fix_left_shapedirs(params["shapedirs"], right["shapedirs"])
        else:
            warnings.warn(
                f"{path}: MANO_RIGHT.pkl not found next to it, so the known left-hand shapedirs bug "
                "cannot be detected; using the left shapedirs as stored",
                UserWarning,
                stacklevel=2,
            )
            fixed = False
        params["left_shapedirs_fixed"] = np.array(fixed)
    if cache:
        try:
            _write_npz_atomic(cache_path, params)
        except OSError as exc:
            warnings.warn(f"could not write MANO cache {cache_path}: {exc}", UserWarning, stacklevel=2)
    return params
