"""Tiny pickles that only use allowed globals must not exhaust memory or crash the interpreter.

The hostile inputs are built the way issue 18 §2 describes them; each runs in a subprocess under a 2 GB
address-space limit, so a regression fails (``MemoryError``, a crash or the subprocess timeout) instead of
taking the machine's memory.
"""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from ev2hands._safe_pickle import PickleSizeError, UnsafePickleError, restricted_loads

REPO = Path(__file__).resolve().parents[2]
LIMIT_BYTES = 2 << 30


def shared_list_bomb(levels: int = 9, fanout: int = 10) -> bytes:
    """``levels`` levels of ``fanout`` references to one shared list: fanout**levels ints once expanded."""
    inner: list = [0] * fanout
    for _ in range(levels - 1):
        inner = [inner] * fanout
    return pickle.dumps({"events": inner, "camera": {}}, protocol=2)


def _expanded_size(obj: object, memo: dict[int, int] | None = None) -> int:
    memo = {} if memo is None else memo
    if not isinstance(obj, list):
        return 1
    if id(obj) not in memo:
        memo[id(obj)] = sum(_expanded_size(child, memo) for child in obj)
    return memo[id(obj)]


def _run_limited(code: str, timeout: float = 240.0) -> subprocess.CompletedProcess:
    """Run ``code`` in a fresh interpreter limited to LIMIT_BYTES of address space."""
    prologue = f"import resource\nresource.setrlimit(resource.RLIMIT_AS, ({LIMIT_BYTES}, {LIMIT_BYTES}))\n"
    env = dict(os.environ, PYTHONPATH=str(REPO / "src"), OMP_NUM_THREADS="1")
    return subprocess.run(
        [sys.executable, "-c", prologue + textwrap.dedent(code)],
        capture_output=True, text=True, timeout=timeout, env=env, cwd=REPO,
    )  # fmt: skip


def test_the_bomb_is_tiny_and_expands_to_a_billion_elements() -> None:
    data = shared_list_bomb()
    assert len(data) < 300
    events = pickle.loads(data)["events"]  # the standard unpickler builds the shared graph: cheap
    assert _expanded_size(events) == 10**9  # what np.asarray would have to build (8 GB as int64)


@pytest.mark.parametrize("entry", ["read_events", "read_ev2hands_r"])
def test_bomb_is_refused_fast_through_the_readers(tmp_path: Path, entry: str) -> None:
    path = tmp_path / "subject_3_event.pickle"
    path.write_bytes(shared_list_bomb())
    result = _run_limited(f"""
        import resource
        from ev2hands._safe_pickle import PickleSizeError
        from ev2hands.events.readers import {entry}
        try:
            {entry}({str(path)!r})
        except PickleSizeError as err:
            print("REFUSED", err)
        print("PEAK_KB", resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
    """)
    assert result.returncode == 0, result.stderr[-2000:]
    assert f"REFUSED {path}: refused: the pickle expands to more than" in result.stdout
    peak_kb = int(result.stdout.split("PEAK_KB")[1])
    assert peak_kb < 1_000_000  # far below the 3.5-3.9 GB the unbounded conversion took


def test_bomb_is_refused_by_the_data_cli(tmp_path: Path) -> None:
    root = tmp_path / "real"
    root.mkdir()
    (root / "subject_3_event.pickle").write_bytes(shared_list_bomb())
    result = _run_limited(f"""
        import sys
        sys.argv = ["ev2hands.data", "data=real", "data.root={root}", "data.test_subjects=[]",
                    "data.train_subjects=[3]"]
        from ev2hands.data.__main__ import main
        main()
    """)
    assert result.returncode == 1, (result.stdout[-1000:], result.stderr[-2000:])
    assert "error: PickleSizeError" in result.stderr and "subject_3_event.pickle" in result.stderr
    assert "MemoryError" not in result.stderr


def _get_put(index: int) -> bytes:
    return b"\x80\x02N" + b"r" + index.to_bytes(4, "little") + b"."


def test_huge_memo_index_is_refused_before_unpickling() -> None:
    # 9 bytes: LONG_BINPUT 2**26 makes the C unpickler allocate and zero a 1 GB memo table (2**31: 32 GB)
    with pytest.raises(PickleSizeError, match=r"m.pkl: memo index 67108864 at opcode 3"):
        restricted_loads(_get_put(1 << 26), "m.pkl")
    assert restricted_loads(_get_put(1), "ok.pkl") is None  # an index the pickler could have written


def _pickle_of(obj_ops: bytes) -> bytes:
    return b"\x80\x02" + obj_ops + b"."


def test_numpy_states_that_crash_numpy_are_refused() -> None:
    # numpy's own __setstate__ trusts these; with the standard unpickler they read foreign memory or
    # crash the interpreter. Here they are rebuilt by _safe_pickle and refused.
    good = np.zeros(2)
    data = pickle.dumps(good, protocol=2)
    # 1) an object array whose list is shorter than its shape (segfault in numpy's setstate)
    obj = pickle.dumps(np.array([1, "b"], dtype=object), protocol=2).replace(
        b"K\x02\x85", b"J\x40\x42\x0f\x00\x85"
    )
    assert obj != pickle.dumps(np.array([1, "b"], dtype=object), protocol=2)
    with pytest.raises(PickleSizeError, match=r"o.pkl: refused: object array of shape \(1000000,\) needs"):
        restricted_loads(obj, "o.pkl")
    # 2) a structured dtype whose field offset lies beyond the item (out-of-bounds reads)
    st = np.zeros(2, [("a", "<f8")])
    raw = pickle.dumps(st, protocol=2)
    assert b"K\x00\x86" in raw  # the field's (dtype, offset 0) pair
    bad = raw.replace(b"K\x00\x86", b"J\x40\x42\x0f\x00\x86", 1)
    with pytest.raises(UnsafePickleError, match=r"s.pkl: refused: inconsistent structured dtype"):
        restricted_loads(bad, "s.pkl")
    # 3) bytes that do not match the declared shape
    short = data.replace(b"K\x02\x85", b"J\x00\xe1\xf5\x05\x85")  # shape (100000000,)
    with pytest.raises(PickleSizeError, match=r"declares shape \(100000000,\) of float64"):
        restricted_loads(short, "a.pkl")
    np.testing.assert_array_equal(restricted_loads(data, "ok.pkl"), good)


@pytest.mark.parametrize(
    ("ops", "message"),
    [
        (b"cnumpy\nndarray\n(J\x00\xe1\xf5\x05\x85tR", r"numpy.ndarray\(...\) called directly"),
        (b"c__builtin__\nbytearray\nJ\x00\x00\x00\x40\x85R", r"bytearray\(1073741824\) would allocate"),
        (b"c__builtin__\nlist\nc__builtin__\nrange\nJ\x00\x00\x00\x40\x85R\x85R", r"range of 1,073,741,824"),
        (b"c__builtin__\nstr\n]\x85R", r"str\(\) of a list"),
        (
            b"c_codecs\nencode\nX\x01\x00\x00\x00aX\x04\x00\x00\x00zlib\x86R",
            r"_codecs.encode with encoding 'zlib' \(only latin1\)",
        ),
    ],
)
def test_guarded_constructors_refuse_before_allocating(ops: bytes, message: str) -> None:
    with pytest.raises(UnsafePickleError, match=r"c.pkl: refused: " + message):
        restricted_loads(_pickle_of(ops), "c.pkl")


def test_cycles_and_deep_nesting_are_refused() -> None:
    cyclic: list = []
    cyclic.append(cyclic)
    with pytest.raises(PickleSizeError, match=r"cy.pkl: refused: the pickle holds a reference cycle"):
        restricted_loads(pickle.dumps(cyclic, protocol=2), "cy.pkl")
    deep = b"\x80\x02" + b"]" * 5000 + b"a" * 4999 + b"."
    with pytest.raises(PickleSizeError, match=r"deep.pkl: refused: containers nested more than 1000 deep"):
        restricted_loads(deep, "deep.pkl")


def test_shared_references_within_the_allowance_still_load() -> None:
    # legitimate sharing (one dtype, one camera dict used twice) is far below the bound
    camera = {"K": np.eye(3)}
    data = {"a": camera, "b": camera, "arrays": [np.arange(4, dtype=">i4"), np.zeros((2, 3), order="F")],
            "t": np.array(["2020-01-01"], dtype="M8[us]"), "u": np.array(["ab"], dtype="U3")}  # fmt: skip
    for protocol in (2, 4, 5):
        out = restricted_loads(pickle.dumps(data, protocol=protocol), "ok.pkl")
        assert out["a"] is out["b"]  # sharing is preserved, not copied
        np.testing.assert_array_equal(out["arrays"][0], np.arange(4))
        assert out["arrays"][0].dtype == np.dtype(">i4") and out["arrays"][1].flags.f_contiguous
        assert out["t"].dtype == np.dtype("M8[us]") and out["u"][0] == "ab"
        assert out["arrays"][0].flags.writeable


def _shared_tuple(levels: int = 10, fanout: int = 10) -> tuple:
    inner: tuple = (0,) * fanout
    for _ in range(levels - 1):
        inner = (inner,) * fanout
    return inner


def _body(obj: object) -> bytes:
    """The opcodes that push ``obj`` (no PROTO, no STOP); pickling a tuple never hashes it."""
    return pickle.dumps(obj, protocol=2)[2:-1]


@pytest.mark.parametrize(
    ("build", "message"),
    [  # built from opcodes: a Python dict or set holding the key would itself hash it for minutes
        (
            lambda: b"\x80\x02}" + _body(_shared_tuple()) + b"K\x01s.",
            r"nested shared tuples expand to more than",
        ),
        (
            lambda: b"\x80\x04(" + _body(_shared_tuple()) + b"\x91.",
            r"nested shared tuples expand to more than",
        ),
        (
            lambda: pickle.dumps({(i, _shared_tuple(6)): i for i in range(5)}, protocol=2),
            r"dict keys / set elements would take more than",
        ),
    ],
)
def test_tuple_hash_bombs_are_refused_before_unpickling(build, message: str) -> None:
    # hashing a tuple walks its whole tree: 10 levels of 10 shared references is 10**10 steps (minutes
    # of CPU for a ~200-byte file); the opcode scan counts tuple trees exactly, before anything is built
    data = build()
    assert len(data) < 2_000
    with pytest.raises(PickleSizeError, match=r"h.pkl: " + message):
        restricted_loads(data, "h.pkl")


def test_called_tuple_and_set_constructors_are_bounded() -> None:
    inner = b"]" + b"(" + b"K\x00" * 17 + b"e"  # a list of 17 zeros
    with pytest.raises(
        PickleSizeError, match=r"t.pkl: refused: an argument expands to more than 16 elements"
    ):
        restricted_loads(b"\x80\x02c__builtin__\ntuple\n" + inner + b"\x85R.", "t.pkl")
    assert restricted_loads(pickle.dumps({(1, 2), (3, 4)}, protocol=2), "ok.pkl") == {(1, 2), (3, 4)}
