"""Hostile pickles execute nothing: every payload class through every entry point that unpickles.

Each payload is first checked to be *live* (the standard unpickler runs it and the marker file appears),
so a test that passes means the restricted unpickler stopped a working exploit, not a broken one.
"""

from __future__ import annotations

import os
import pickle
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from ev2hands._safe_pickle import ALLOWED_GLOBALS, UnsafePickleError, restricted_loads
from ev2hands.events.readers import read_ev2hands_r, read_events


def _u(text: str) -> bytes:
    """SHORT_BINUNICODE / BINUNICODE opcode for ``text``."""
    data = text.encode()
    if len(data) < 256:
        return b"\x8c" + bytes([len(data)]) + data
    return b"X" + len(data).to_bytes(4, "little") + data


class _System:
    def __init__(self, command: str) -> None:
        self.command = command

    def __reduce__(self) -> tuple:
        return (os.system, (self.command,))


def payload_reduce(marker: Path, tmp: Path) -> tuple[bytes, str]:
    """Classic ``__reduce__`` → ``os.system`` (pickled as ``posix.system``)."""
    body = {"events": np.zeros((1, 5)), "joints": _System(f"touch {marker}")}
    return pickle.dumps(body, protocol=2), "system"


def payload_dotted(marker: Path, tmp: Path) -> tuple[bytes, str]:
    """Protocol 4 STACK_GLOBAL with a dotted name through a numpy module: ``numpy.lib._npyio_impl`` +
    ``os.system`` (resolved as an attribute chain by the standard unpickler)."""
    call = _u("numpy.lib._npyio_impl") + _u("os.system") + b"\x93" + _u(f"touch {marker}") + b"\x85R"
    return b"\x80\x04}" + _u("events") + call + b"s.", "os.system"


def payload_exec(marker: Path, tmp: Path) -> tuple[bytes, str]:
    """A numpy helper that calls ``exec``: ``numpy.testing._private.utils.runstring(code, {})``."""
    code = f"open({str(marker)!r}, 'w').write('ran')"
    return b"\x80\x02cnumpy.testing._private.utils\nrunstring\n" + _u(code) + b"}\x86R.", "runstring"


def payload_np_load(marker: Path, tmp: Path) -> tuple[bytes, str]:
    """``numpy.load(second, None, True)`` (allow_pickle) on a second file whose object array runs code."""
    second = tmp / "second.npy"
    np.save(second, np.array([_System(f"touch {marker}"), 1], dtype=object), allow_pickle=True)
    call = b"cnumpy\nload\n" + _u(str(second)) + b"N\x88\x87R"
    return b"\x80\x02}" + _u("events") + call + b"s.", "numpy.load"


PAYLOADS: dict[str, Callable[[Path, Path], tuple[bytes, str]]] = {
    "reduce_os_system": payload_reduce,
    "proto4_dotted_numpy_module": payload_dotted,
    "numpy_helper_exec": payload_exec,
    "np_load_allow_pickle_chain": payload_np_load,
}


def _write_payload(kind: str, path: Path, tmp: Path) -> tuple[Path, str]:
    marker = tmp / f"marker-{kind}"
    data, refused = PAYLOADS[kind](marker, tmp)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)
    return marker, refused


@pytest.mark.parametrize("kind", sorted(PAYLOADS))
def test_payload_is_live_with_the_standard_unpickler(kind: str, tmp_path: Path) -> None:
    marker, _ = _write_payload(kind, tmp_path / "p.pkl", tmp_path)
    try:
        pickle.loads((tmp_path / "p.pkl").read_bytes())
    except Exception:
        pass  # some payloads return values that are not a recording; the side effect is what matters
    assert marker.exists(), f"payload {kind} is not live: the test would prove nothing"


def _check_refused(err: BaseException, path: Path, refused: str, marker: Path) -> None:
    message = str(err)
    assert path.name in message, message
    assert refused in message and "refused global" in message, message
    assert not marker.exists(), "the payload ran"


@pytest.mark.parametrize("kind", sorted(PAYLOADS))
def test_read_events_refuses(kind: str, tmp_path: Path) -> None:
    path = tmp_path / "rec.pkl"
    marker, refused = _write_payload(kind, path, tmp_path)
    with pytest.raises(UnsafePickleError) as info:
        read_events(path)
    _check_refused(info.value, path, refused, marker)


@pytest.mark.parametrize("kind", sorted(PAYLOADS))
def test_read_ev2hands_r_refuses(kind: str, tmp_path: Path) -> None:
    path = tmp_path / "subject_1_event.pickle"
    marker, refused = _write_payload(kind, path, tmp_path)
    with pytest.raises(UnsafePickleError) as info:
        read_ev2hands_r(path)
    _check_refused(info.value, path, refused, marker)


@pytest.mark.parametrize("kind", sorted(PAYLOADS))
def test_real_datamodule_refuses(kind: str, tmp_path: Path) -> None:
    from ev2hands.data import RealEventsDataModule

    path = tmp_path / "real" / "subject_1_event.pickle"
    marker, refused = _write_payload(kind, path, tmp_path)
    dm = RealEventsDataModule(path.parent, train_subjects=[1], batch_size=2)
    with pytest.raises(UnsafePickleError) as info:
        dm.setup("fit")
    _check_refused(info.value, path, refused, marker)


@pytest.mark.parametrize("kind", sorted(PAYLOADS))
def test_load_hand_model_refuses(kind: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from ev2hands.hands import load_hand_model

    monkeypatch.setenv("EV2HANDS_CACHE_DIR", str(tmp_path / "cache"))
    path = tmp_path / "mano" / "MANO_RIGHT.pkl"
    marker, refused = _write_payload(kind, path, tmp_path)
    with pytest.raises(UnsafePickleError) as info:
        load_hand_model("right", model_path=path.parent)
    _check_refused(info.value, path, refused, marker)


def test_allow_list_is_exact_and_plain_data_loads() -> None:
    # No module-prefix entries and nothing that can call code: only array/dtype/scalar rebuilding helpers,
    # codecs.encode, OrderedDict and builtin container/number types.
    modules = {m for m, _ in ALLOWED_GLOBALS}
    cores = {f"numpy.{core}.{sub}" for core in ("core", "_core") for sub in ("multiarray", "numeric")}
    allowed_modules = {"numpy", "_codecs", "collections", "builtins", "__builtin__"} | cores
    assert modules <= allowed_modules
    assert ("numpy", "load") not in ALLOWED_GLOBALS and ("builtins", "eval") not in ALLOWED_GLOBALS
    data = {"a": np.arange(6.0).reshape(2, 3), "s": np.float32(2.5), "st": np.zeros(2, [("x", "<u2")]),
            "o": np.array([1, "b"], dtype=object), "l": [1, (2, 3)], "set": {1}}  # fmt: skip
    for protocol in (2, 4, 5):
        out = restricted_loads(pickle.dumps(data, protocol=protocol), "mem")
        np.testing.assert_array_equal(out["a"], data["a"])
        assert out["s"] == np.float32(2.5) and out["st"].dtype == data["st"].dtype
        assert out["o"].tolist() == [1, "b"] and out["l"] == [1, (2, 3)] and out["set"] == {1}


def test_dotted_name_refused_even_for_an_allowed_module(tmp_path: Path) -> None:
    # numpy.dtype is allowed; "dtype.__class__" through STACK_GLOBAL must still be refused.
    data = b"\x80\x04" + _u("numpy") + _u("dtype.__class__") + b"\x93."
    with pytest.raises(UnsafePickleError, match=r"x.pkl: refused global 'numpy.dtype.__class__'"):
        restricted_loads(data, str(tmp_path / "x.pkl"))


def test_persistent_ids_and_garbage_are_clear_errors(tmp_path: Path) -> None:
    with pytest.raises(UnsafePickleError, match=r"p.pkl: refused a persistent id"):
        restricted_loads(b"\x80\x02" + _u("x") + b"Q.", "p.pkl")
    with pytest.raises(ValueError, match=r"g.pkl: cannot unpickle the file"):
        restricted_loads(b"\x80\x02}q\x00(X\x01\x00\x00", "g.pkl")
