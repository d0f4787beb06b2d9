"""The one restricted unpickler of the project (Ev2Hands-R recordings, MANO pickles).

Unpickling a file runs whatever callables the file names, so every pickle is treated as hostile. The
unpickler here resolves **only** the exact ``(module, name)`` pairs of :data:`ALLOWED_GLOBALS` — what numpy
arrays, dtypes and scalars and plain containers need — plus the pairs a caller adds explicitly (the MANO
loader adds scipy's ``csc_matrix`` and inert chumpy stand-ins). Everything else is refused with
:class:`UnsafePickleError` naming the file and the refused global, *before* anything is called:

* no module prefixes (``numpy.*`` is not allowed as a whole: ``numpy.load``, ``numpy.lib`` helpers that call
  ``exec`` or open a second file are refused);
* no dotted names (protocol 4 ``STACK_GLOBAL`` resolves ``name="os.system"`` as an attribute chain; any
  ``.`` in a name is refused even for an allowed module);
* no persistent ids, no extension-registry codes outside the allow-list (they also go through
  :meth:`find_class`).

Allowed globals are not harmless by themselves, so what a pickle builds is bounded too (a refusal raises
:class:`PickleSizeError`, naming the file, before anything large is allocated):

* **the opcode stream** is scanned first (:mod:`pickletools`): at most :data:`MAX_OPCODES` opcodes, memo
  indices no larger than the number of opcodes before them (the C unpickler grows its memo table to the
  largest index: a 9-byte ``LONG_BINPUT 2**31`` would take 32 GB), declared lengths within the file, and
  a shadow stack that sizes every tuple tree exactly (tuples are immutable): hashing a dict key or set
  element walks its tuple tree, so nested shared tuples are a CPU bomb (10 levels of 10 references: 10¹⁰
  steps from ~200 bytes); tuple trees and the total hashing work are bounded like the graph below;
* **numpy objects are rebuilt by this module**, never by numpy's ``__setstate__`` (which trusts its state:
  a dtype field offset beyond the item size reads foreign memory, an object array state whose list is
  shorter than its shape crashes the interpreter). An array's bytes must match its declared shape and
  dtype exactly; ``ndarray(shape)`` called directly, and ``_reconstruct`` with a non-empty shape, are
  refused; structured dtypes are rebuilt from their field list (numpy checks the offsets);
* **builtin constructors** are called through guards: no ``bytes(n)``/``bytearray(n)`` of more than
  :data:`MAX_CALL_BYTES`, no ``range`` longer than that, ``str()`` only of text/bytes (``str`` of a shared
  nested list would expand it), no argument expanding beyond the graph bound below (``set()`` of shared
  tuples hashes them whole), ``tuple()`` of at most :data:`MAX_CALLED_TUPLE` elements (picklers write
  tuples as opcodes, which the scan sizes);
* **the loaded graph** is walked once: shared references are counted as often as they are reachable (what
  ``np.asarray``, ``repr`` or a copy would expand them to), arrays by their element count, text by its
  length. The total may exceed the file's byte count only by :data:`EXPANSION_ALLOWANCE`
  (a tree without sharing cannot: every element costs at least one byte of pickle); nesting deeper than
  :data:`MAX_NESTING` and reference cycles are refused.

A 234-byte pickle of 9 levels of 10 shared references (10⁹ elements once expanded) is therefore refused in
milliseconds instead of exhausting memory in ``np.asarray``.
"""

from __future__ import annotations

import builtins
import collections
import copyreg
import io
import itertools
import math
import os
import pickle
import pickletools
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "ALLOWED_GLOBALS",
    "EXPANSION_ALLOWANCE",
    "MAX_CALL_BYTES",
    "MAX_NESTING",
    "MAX_OPCODES",
    "PickleSizeError",
    "UnsafePickleError",
    "restricted_load",
    "restricted_loads",
]

#: Most opcodes a pickle may hold (event and MANO pickles store arrays as a few opcodes each).
MAX_OPCODES = 1 << 24
#: Elements the loaded graph may expand to beyond the file's byte count (allowance for shared objects).
EXPANSION_ALLOWANCE = 1 << 22
#: Largest ``bytes(n)`` / ``bytearray(n)`` / ``range`` a pickle may ask a builtin constructor for.
MAX_CALL_BYTES = 1 << 24
#: Deepest container nesting accepted (deeper graphs break ``repr``, ``np.asarray`` and copies).
MAX_NESTING = 1000


class UnsafePickleError(ValueError):
    """A pickle names a global outside the allow-list (the file may try to run code)."""


class PickleSizeError(UnsafePickleError):
    """A pickle would build far more than the file holds (shared references, declared sizes, memo indices)."""


def _numpy_core(module: str, name: str) -> Callable[[], Any]:
    # numpy 2 moved numpy.core to numpy._core; pickles written by numpy 1.x name the old path.
    def resolve() -> Any:
        import importlib

        try:
            core = importlib.import_module(f"numpy._core.{module}")
        except ImportError:  # numpy < 2
            core = importlib.import_module(f"numpy.core.{module}")
        return getattr(core, name)

    return resolve


class _Refusal(Exception):
    """Raised by a guard during unpickling; turned into :class:`UnsafePickleError` naming the file."""

    def __init__(self, message: str, size: bool = True) -> None:
        super().__init__(message)
        self.size = size


# --- numpy objects, rebuilt here -------------------------------------------------------------------------


class _NdarrayType:
    """What ``numpy.ndarray`` resolves to: only usable as the array type of ``_reconstruct``."""

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        raise _Refusal("numpy.ndarray(...) called directly (allocates any declared shape); only numpy's own "
                       "_reconstruct form of an array is accepted", size=False)  # fmt: skip


_NDARRAY = _NdarrayType()


class _DtypeProxy:
    """A dtype as pickled: ``numpy.dtype(spec, align, copy)`` then ``BUILD`` with numpy's state tuple."""

    def __init__(self, spec: Any, align: Any = False, copy: Any = False) -> None:
        if isinstance(spec, bytes):
            spec = spec.decode("latin1")
        if not isinstance(spec, str) or len(spec) > 32:
            raise _Refusal(f"numpy.dtype({spec!r:.60}) is not a dtype code", size=False)
        try:
            self.base = np.dtype(spec)
        except (TypeError, ValueError) as err:
            raise _Refusal(f"numpy.dtype({spec!r}) is not a dtype ({err})", size=False) from err
        self.align = bool(align)
        self.state: tuple | None = None
        self._dtype: np.dtype | None = None

    def __setstate__(self, state: Any) -> None:
        if self.state is not None or not isinstance(state, tuple) or len(state) not in (8, 9):
            raise _Refusal(f"unexpected numpy dtype state {state!r:.80}", size=False)
        self.state = state

    def resolve(self) -> np.dtype:
        if self._dtype is None:
            self._dtype = self._build()
        return self._dtype

    def _build(self) -> np.dtype:
        dtype = self.base
        if self.state is None:
            return dtype
        byteorder, subarray, names, fields, elsize = self.state[1:6]
        if subarray is not None:
            if not (
                isinstance(subarray, tuple) and len(subarray) == 2 and isinstance(subarray[0], _DtypeProxy)
            ):
                raise _Refusal(f"unexpected numpy subarray dtype state {subarray!r:.80}", size=False)
            shape = _shape(subarray[1])
            dtype = np.dtype((subarray[0].resolve(), shape))
        elif names is not None or fields is not None:
            dtype = _structured(names, fields, elsize, self.align)
        elif dtype.kind in "Mm" and len(self.state) == 9:
            unit = self.state[8]
            if isinstance(unit, tuple) and len(unit) == 2 and isinstance(unit[1], tuple):
                unit = unit[1]  # numpy >= 1.7: (metadata, (unit, num, den, events))
            if not (isinstance(unit, tuple) and len(unit) >= 2 and isinstance(unit[0], bytes | str)):
                raise _Refusal(f"unexpected numpy datetime state {unit!r:.80}", size=False)
            name = unit[0].decode("ascii") if isinstance(unit[0], bytes) else unit[0]
            dtype = np.dtype(f"{dtype.str}[{int(unit[1])}{name}]")
        elif elsize not in (-1, dtype.itemsize):
            raise _Refusal(f"dtype {dtype} declares item size {elsize}", size=False)
        if byteorder in ("<", ">") and dtype.byteorder not in ("|",) and dtype.names is None:
            dtype = dtype.newbyteorder(byteorder)
        elif byteorder not in ("<", ">", "|", "="):
            raise _Refusal(f"unexpected numpy byte order {byteorder!r:.20}", size=False)
        if dtype.hasobject and dtype != np.dtype(object):
            raise _Refusal(f"dtype {dtype} mixes Python objects into a structured/subarray dtype", size=False)
        return dtype


def _shape(value: Any) -> tuple[int, ...]:
    if not isinstance(value, tuple) or len(value) > 32 or not all(type(n) is int and n >= 0 for n in value):
        raise _Refusal(f"array shape {value!r:.80} is not a tuple of non-negative ints", size=False)
    return value


def _structured(names: Any, fields: Any, elsize: Any, align: bool) -> np.dtype:
    if not isinstance(names, tuple) or not isinstance(fields, dict) or set(names) != set(fields):
        raise _Refusal("unexpected structured dtype state (names and fields disagree)", size=False)
    formats, offsets = [], []
    for name in names:
        entry = fields[name]
        if not (isinstance(entry, tuple) and len(entry) in (2, 3) and isinstance(entry[0], _DtypeProxy)):
            raise _Refusal(f"unexpected structured dtype field {name!r:.40}", size=False)
        formats.append(entry[0].resolve())
        offsets.append(int(entry[1]))
    try:  # numpy checks every field lies inside the item
        spec = {"names": list(names), "formats": formats, "offsets": offsets, "itemsize": int(elsize)}
        return np.dtype(spec, align=align)
    except (TypeError, ValueError) as err:
        raise _Refusal(f"inconsistent structured dtype ({err})", size=False) from err


def _dtype_of(value: Any) -> np.dtype:
    if isinstance(value, _DtypeProxy):
        return value.resolve()
    if isinstance(value, bytes | str) and len(value) <= 32:
        return _DtypeProxy(value).resolve()
    raise _Refusal(f"expected a numpy dtype, got {type(value).__name__}", size=False)


def _raw_bytes(raw: Any) -> bytes | bytearray | memoryview:
    if isinstance(raw, str):  # Python 2 byte strings read with encoding="latin1"
        return raw.encode("latin1")
    if isinstance(raw, bytes | bytearray):
        return raw
    if isinstance(raw, pickle.PickleBuffer):
        return raw.raw()
    raise _Refusal(f"array data must be bytes, got {type(raw).__name__}", size=False)


def _array_from(raw: Any, dtype: np.dtype, shape: tuple[int, ...], order: str) -> np.ndarray:
    count = math.prod(shape)
    if dtype == np.dtype(object):
        if not isinstance(raw, list) or len(raw) != count:
            raise _Refusal(f"object array of shape {shape} needs a list of {count} items")
        arr = np.empty(count, dtype=object)
        for i, item in enumerate(raw):
            arr[i] = item
        return arr.reshape(shape, order=order)
    data = _raw_bytes(raw)
    if count and dtype.itemsize == 0:
        raise _Refusal(f"array of shape {shape} has zero-size items ({dtype})")
    if len(data) != count * dtype.itemsize:
        raise _Refusal(
            f"array declares shape {shape} of {dtype} ({count * dtype.itemsize:,} bytes) but holds "
            f"{len(data):,} bytes"
        )
    return np.frombuffer(data, dtype=dtype, count=count).reshape(shape, order=order)


class _ArrayProxy:
    """An array as pickled: ``_reconstruct(ndarray, (0,), b'b')`` then ``BUILD`` with its state."""

    def __init__(self) -> None:
        self.array: np.ndarray | None = None

    def __setstate__(self, state: Any) -> None:
        if self.array is not None or not isinstance(state, tuple) or len(state) not in (4, 5):
            raise _Refusal(f"unexpected numpy array state {type(state).__name__}", size=False)
        shape, dtype, fortran, raw = state[-4:]
        arr = _array_from(raw, _dtype_of(dtype), _shape(shape), "F" if fortran else "C")
        self.array = arr.copy(order="K") if not arr.flags.writeable or arr.base is not None else arr


def _make_dtype(spec: Any, align: Any = False, copy: Any = False) -> _DtypeProxy:
    """What ``numpy.dtype`` resolves to (a function, so ``NEWOBJ`` cannot make an uninitialised proxy)."""
    return _DtypeProxy(spec, align, copy)


def _reconstruct(subtype: Any, shape: Any, dtype: Any) -> _ArrayProxy:
    if subtype is not _NDARRAY:
        raise _Refusal("_reconstruct of a type other than numpy.ndarray", size=False)
    if math.prod(_shape(shape)) > 1:  # numpy always writes shape (0,); the state sets the real one
        raise _Refusal(f"_reconstruct with shape {shape} (numpy writes (0,))")
    return _ArrayProxy()


def _scalar(dtype: Any, data: Any = None) -> Any:
    real = _dtype_of(dtype)
    if real == np.dtype(object):
        return data
    raw = _raw_bytes(data)
    if len(raw) != real.itemsize or real.itemsize == 0:
        raise _Refusal(f"numpy scalar of {real} needs {real.itemsize} bytes, got {len(raw)}")
    return np.frombuffer(raw, dtype=real, count=1)[0].copy()


def _frombuffer(buf: Any, dtype: Any, shape: Any, order: Any) -> np.ndarray:
    if order not in ("C", "F"):
        raise _Refusal(f"unexpected array order {order!r:.20}", size=False)
    return _array_from(buf, _dtype_of(dtype), _shape(shape), order)


# --- builtin constructors, guarded ------------------------------------------------------------------------


def _check_call_arg(name: str, value: Any) -> None:
    if isinstance(value, int) and name in ("bytes", "bytearray") and value > MAX_CALL_BYTES:
        raise _Refusal(f"{name}({value}) would allocate {value:,} bytes")
    if isinstance(value, range | _DtypeProxy | _ArrayProxy) and name != "range":
        if isinstance(value, range) and len(value) <= MAX_CALL_BYTES:
            return
        raise _Refusal(f"{name}() of a {type(value).__name__}")


#: Largest ``tuple(x)`` a pickle may call (picklers write tuples as opcodes, whose hashing cost the opcode
#: scan bounds; a called ``tuple`` escapes that count, so it may only be tiny).
MAX_CALLED_TUPLE = 16


def _guarded_builtin(name: str, limit: int) -> Callable[..., Any]:
    real = getattr(builtins, name)
    if name == "tuple":
        limit = MAX_CALLED_TUPLE

    def call(*args: Any) -> Any:
        for arg in args:
            _check_call_arg(name, arg)
            _expanded_weight(arg, limit)  # tuple()/set()/dict() of a shared graph would hash/copy it whole
        if name == "str" and args and not isinstance(args[0], str | bytes | bytearray):
            raise _Refusal(f"str() of a {type(args[0]).__name__} (only text and bytes)", size=False)
        out = real(*args)
        if name == "range":
            try:
                length = len(out)
            except OverflowError:
                length = MAX_CALL_BYTES + 1
            if length > MAX_CALL_BYTES:
                raise _Refusal(f"range of {length:,} values")
        return out

    call.__name__ = name
    return call


def _codecs_encode(text: Any, encoding: Any = "utf-8", errors: Any = "strict") -> bytes:
    # how Python 3 pickles bytes at protocol <= 2: _codecs.encode(str, "latin1")
    if not isinstance(text, str) or encoding not in ("latin1", "latin-1", "iso-8859-1"):
        raise _Refusal(f"_codecs.encode with encoding {encoding!r:.20} (only latin1)", size=False)
    return text.encode("latin1")


def _ordered_dict(*args: Any) -> collections.OrderedDict:
    for arg in args:
        _check_call_arg("OrderedDict", arg)
        _expanded_weight(arg, MAX_CALL_BYTES)
    return collections.OrderedDict(*args)


_BUILTIN_NAMES = ("dict", "list", "tuple", "set", "frozenset", "int", "float", "complex", "bool", "str",
                  "bytes", "bytearray", "slice", "range")  # fmt: skip

#: Exact ``(module, name)`` pairs any restricted unpickle may resolve, with how to resolve each.
_GLOBALS: dict[tuple[str, str], Callable[[], Any]] = {
    ("numpy", "ndarray"): lambda: _NDARRAY,
    ("numpy", "dtype"): lambda: _make_dtype,
    ("_codecs", "encode"): lambda: _codecs_encode,  # Python 2 byte strings (latin1)
    ("collections", "OrderedDict"): lambda: _ordered_dict,
}
for _prefix in ("numpy.core", "numpy._core"):
    _GLOBALS[(f"{_prefix}.multiarray", "_reconstruct")] = lambda: _reconstruct
    _GLOBALS[(f"{_prefix}.multiarray", "scalar")] = lambda: _scalar
    _GLOBALS[(f"{_prefix}.numeric", "_frombuffer")] = lambda: _frombuffer
_BUILTINS = {(module, name): name for module in ("builtins", "__builtin__") for name in _BUILTIN_NAMES}
#: Every ``(module, name)`` pair any restricted unpickle may resolve (builtins are bound per file, with
#: its expansion limit).
ALLOWED_GLOBALS: frozenset[tuple[str, str]] = frozenset(_GLOBALS) | frozenset(_BUILTINS)


def _reconstructor(cls: Any, base: Any, state: Any) -> Any:
    """``copyreg._reconstructor`` for plain classes only (``base is object``, as Python 2 pickles write)."""
    if base is not object or not isinstance(cls, type):
        raise _Refusal("copyreg._reconstructor with a base other than object", size=False)
    return copyreg._reconstructor(cls, object, state)  # type: ignore[attr-defined]


#: Globals needed to rebuild Python-2 style instances of *allowed* classes (MANO's chumpy objects).
RECONSTRUCTOR_GLOBALS: dict[tuple[str, str], Any] = {
    ("copyreg", "_reconstructor"): _reconstructor,
    ("copy_reg", "_reconstructor"): _reconstructor,
    ("builtins", "object"): object,
    ("__builtin__", "object"): object,
}


# --- the opcode scan and the graph check ------------------------------------------------------------------

_PUT_OPS = frozenset({"PUT", "BINPUT", "LONG_BINPUT"})
_GET_OPS = frozenset({"GET", "BINGET", "LONG_BINGET"})
_TUPLE_OPS = frozenset({"EMPTY_TUPLE", "TUPLE", "TUPLE1", "TUPLE2", "TUPLE3"})
_KEEP_FIRST_OPS = frozenset({"APPEND", "APPENDS", "SETITEM", "SETITEMS", "ADDITEMS", "BUILD"})


class _ShadowStack:
    """The unpickler's stack with one number per item instead of the object: the size of its tuple tree
    (shared references counted as often as they are reachable; any other item counts 1). Tuples are
    immutable, so this is exact before anything is built: hashing a tuple (a dict key, a set element)
    costs its tree size, which shared references make exponential in the file size."""

    def __init__(self, source: str, limit: int) -> None:
        self.source = source
        self.limit = limit
        self.items: list[int] = []
        self.marks: list[int] = []
        self.memo: dict[int, int] = {}
        self.hash_work = 0

    def refuse(self, what: str) -> PickleSizeError:
        return PickleSizeError(f"{self.source}: {what} — refused before unpickling")

    def corrupt(self, name: str) -> ValueError:
        return ValueError(
            f"{self.source}: cannot unpickle the file (corrupt pickle: {name} on a short stack)"
        )

    def step(self, name: str, arg: Any, before: list[Any]) -> None:
        items = self.items
        if name == "MARK":
            self.marks.append(len(items))
        elif name in _GET_OPS:
            items.append(self.memo.get(int(arg), 1))
        elif name in _PUT_OPS or name == "MEMOIZE":
            if not items:
                raise self.corrupt(name)
            self.memo[int(arg) if name != "MEMOIZE" else len(self.memo)] = items[-1]
        elif name == "DUP":
            items.append(items[-1] if items else 1)
        elif name == "POP" and self.marks and len(items) == self.marks[-1]:
            self.marks.pop()  # POP with nothing above the mark drops the mark
        else:
            self._generic(name, before)

    def _generic(self, name: str, before: list[Any]) -> None:
        items = self.items
        sliced: list[int] = []
        below = len(before)
        if pickletools.markobject in before:
            if not self.marks:
                raise self.corrupt(name)
            start = self.marks.pop()
            sliced, items[start:] = items[start:], []
            below = before.index(pickletools.markobject)
        if len(items) < below:
            raise self.corrupt(name)
        popped = items[len(items) - below :] if below else []
        del items[len(items) - below :]
        keys: list[int] = []
        if name == "SETITEM":
            keys = popped[1:2]
        elif name in ("SETITEMS", "DICT"):
            keys = sliced[0::2]
        elif name in ("ADDITEMS", "FROZENSET"):
            keys = sliced
        if keys:
            self.hash_work += sum(keys)
            if self.hash_work > self.limit:
                raise self.refuse(
                    f"dict keys / set elements would take more than {self.limit:,} steps to hash (nested "
                    "shared tuples)"
                )
        op = _OPCODES[name]
        if name in _TUPLE_OPS:
            weight = 1 + sum(popped) + sum(sliced)
            if weight > self.limit:
                raise self.refuse(f"nested shared tuples expand to more than {self.limit:,} elements")
            items.append(weight)
        elif name in _KEEP_FIRST_OPS and popped:
            items.append(popped[0])
        else:
            items.extend([1] * len(op.stack_after))


_OPCODES = {op.name: op for op in pickletools.opcodes}
#: Opcodes that only push one new non-tuple item.
_PUSH_ONE = frozenset(
    op.name
    for op in pickletools.opcodes
    if not op.stack_before
    and len(op.stack_after) == 1
    and op.stack_after[0] is not pickletools.markobject
    and op.name not in _GET_OPS | _TUPLE_OPS
)


def _scan(data: bytes, source: str, limit: int) -> None:
    """Walk the opcodes without building anything: bounded count, sane memo indices, lengths in the file,
    bounded tuple trees and hashing work (:class:`_ShadowStack`)."""
    count = 0
    shadow = _ShadowStack(source, limit)
    try:
        for count, (op, arg, _pos) in enumerate(pickletools.genops(data), 1):
            if count > MAX_OPCODES:
                raise PickleSizeError(
                    f"{source}: the pickle holds more than {MAX_OPCODES:,} opcodes; event and MANO pickles "
                    "store arrays as bytes — refused before unpickling"
                )
            name = op.name
            if name in _PUSH_ONE:  # the common case (numbers, strings, empty containers, globals)
                shadow.items.append(1)
                continue
            if name in _PUT_OPS and int(arg) >= count:
                raise PickleSizeError(
                    f"{source}: memo index {arg} at opcode {count} (a pickler numbers its memo from 0; a "
                    "large index makes the unpickler allocate a table that size) — refused before unpickling"
                )
            shadow.step(name, arg, op.stack_before)
    except UnsafePickleError:
        raise
    except Exception as err:  # pickletools raises ValueError for truncated or unknown opcodes
        if isinstance(err, ValueError) and str(err).startswith(source):
            raise
        raise ValueError(f"{source}: cannot unpickle the file (corrupt pickle: {err})") from err


def _expanded_weight(obj: Any, limit: int) -> int:
    """Elements ``obj`` expands to (containers walked with shared references counted each time; arrays by
    size, text by length), stopping with :class:`_Refusal` beyond ``limit``. Cycles count once."""
    sizes: dict[int, int] = {}
    keep: list[Any] = []

    def leaf(item: Any) -> int | None:
        if isinstance(item, list | tuple | dict | set | frozenset):
            return None
        if isinstance(item, (*_TEXT_TYPES, range)):
            return max(1, len(item))
        if isinstance(item, np.ndarray):
            return max(1, item.size)
        return 1

    first = leaf(obj)
    if first is not None:
        return first
    stack: list[list[Any]] = [[obj, iter(_container_items(obj)), 1]]
    sizes[id(obj)] = 1  # in progress: a cycle counts once (the load walk refuses cycles)
    while stack:
        frame = stack[-1]
        child = next(frame[1], _END)
        if child is _END:
            stack.pop()
            sizes[id(frame[0])] = frame[2]
            if stack:
                stack[-1][2] += frame[2]
                if stack[-1][2] > limit:
                    raise _Refusal(f"an argument expands to more than {limit:,} elements")
            continue
        weight = leaf(child)
        if weight is None:
            weight = sizes.get(id(child))
        if weight is None:
            sizes[id(child)] = 1
            keep.append(child)
            stack.append([child, iter(_container_items(child)), 1])
            continue
        frame[2] += weight
        if frame[2] > limit:
            raise _Refusal(f"an argument expands to more than {limit:,} elements")
    return sizes[id(obj)]


_END = object()


def _container_items(obj: Any) -> Any:
    return itertools.chain.from_iterable(obj.items()) if isinstance(obj, dict) else obj


_SCALAR_TYPES = frozenset({int, float, complex, bool, type(None), slice, np.dtype})
_FAST_SCALARS = frozenset({int, float, bool, type(None), str})
_TEXT_TYPES = (str, bytes, bytearray)


class _Walk:
    """Replace proxies by real numpy objects and bound the expanded size (iterative post-order)."""

    def __init__(self, source: str, limit: int) -> None:
        self.source = source
        self.limit = limit
        self.done: dict[int, tuple[Any, int]] = {}  # keyed by id: ``keep`` holds every visited object
        self.keep: list[Any] = []

    def refuse(self, what: str) -> PickleSizeError:
        return PickleSizeError(f"{self.source}: refused: {what}; nothing from this file was converted")

    def unwrap(self, obj: Any) -> Any:
        """The real numpy object behind a proxy (anything else unchanged)."""
        if isinstance(obj, _DtypeProxy):
            return obj.resolve()
        if isinstance(obj, _ArrayProxy):
            if obj.array is None:
                raise self.refuse("an array without its state (data)")
            return obj.array
        return obj

    def leaf(self, obj: Any) -> tuple[Any, int] | None:
        """(result, weight) of a non-container (already unwrapped), or None for a container."""
        kind = type(obj)
        if kind in _SCALAR_TYPES or isinstance(obj, np.generic | np.dtype):
            return obj, 1
        if isinstance(obj, _TEXT_TYPES):
            return obj, max(1, len(obj))
        if kind is range:
            return obj, max(1, len(obj))
        if isinstance(obj, np.ndarray) and not obj.dtype.hasobject:
            return obj, max(1, obj.size)
        return None

    @staticmethod
    def children(obj: Any) -> list[Any]:
        if isinstance(obj, dict):
            return list(itertools.chain.from_iterable(obj.items()))
        if isinstance(obj, list | tuple | set | frozenset):
            return list(obj)
        if isinstance(obj, np.ndarray):  # object arrays
            return list(obj.reshape(-1, order="A"))
        if hasattr(obj, "__dict__") and not isinstance(obj, type):
            return list(vars(obj).values())
        return []

    def rebuild(self, obj: Any, kids: list[Any], results: list[Any]) -> Any:
        if all(a is b for a, b in zip(kids, results, strict=True)):
            return obj
        if isinstance(obj, dict):
            items = list(zip(results[::2], results[1::2], strict=True))
            obj.clear()
            try:
                obj.update(items)
            except TypeError as err:
                raise self.refuse(f"a dict key holds an array ({err})") from err
            return obj
        if isinstance(obj, list):
            obj[:] = results
            return obj
        if isinstance(obj, np.ndarray):
            flat = obj.reshape(-1, order="A")  # a view: object arrays built here are contiguous
            for i, item in enumerate(results):
                flat[i] = item
            return obj
        if isinstance(obj, tuple | set | frozenset):
            try:
                return type(obj)(results)
            except TypeError as err:
                raise self.refuse(f"a set holds an array ({err})") from err
        names = list(vars(obj))
        vars(obj).update(zip(names, results, strict=True))
        return obj

    def run(self, root: Any) -> Any:
        root = self.unwrap(root)
        first = self.leaf(root)
        if first is not None:
            self.check(first[1])
            return first[0]
        # frame: [object, children, next index, results, weight]
        stack: list[list[Any]] = [[root, self.children(root), 0, [], 1]]
        active = {id(root)}
        while True:
            frame = stack[-1]
            obj, kids, i, results = frame[0], frame[1], frame[2], frame[3]
            if i == len(kids):
                stack.pop()
                active.discard(id(obj))
                result = self.rebuild(obj, kids, results)
                self.done[id(obj)] = (result, frame[4])
                if not stack:
                    return result
                parent = stack[-1]
                parent[3].append(result)
                parent[4] += frame[4]
                self.check(parent[4])
                continue
            n = len(kids)
            while i < n and type(kids[i]) in _FAST_SCALARS:  # numbers and text need no bookkeeping
                kid = kids[i]
                results.append(kid)
                frame[4] += (len(kid) or 1) if type(kid) is str else 1
                i += 1
            frame[2] = i
            if i == n:
                self.check(frame[4])
                continue
            frame[2] = i + 1
            kid = self.unwrap(kids[i])
            known = self.leaf(kid)
            if known is None:
                known = self.done.get(id(kid))
            if known is not None:
                results.append(known[0])
                frame[4] += known[1]
                self.check(frame[4])
                continue
            if id(kid) in active:
                raise self.refuse("the pickle holds a reference cycle (a container inside itself)")
            if len(stack) >= MAX_NESTING:
                raise self.refuse(f"containers nested more than {MAX_NESTING} deep")
            active.add(id(kid))
            self.keep.append(kid)
            stack.append([kid, self.children(kid), 0, [], 1])

    def check(self, weight: int) -> None:
        if weight > self.limit:
            raise self.refuse(
                f"the pickle expands to more than {self.limit:,} elements (shared references and declared "
                "array sizes counted as often as they are reachable), far more than its bytes can hold"
            )


class _RestrictedUnpickler(pickle.Unpickler):
    def __init__(
        self,
        file: io.BytesIO,
        source: str,
        extra: Mapping[tuple[str, str], Any],
        resolve: Callable[[str, str], Any | None] | None,
        encoding: str,
        limit: int,
    ) -> None:
        super().__init__(file, encoding=encoding)
        self.source = source
        self.extra = extra
        self.resolve = resolve
        self.builtins = {name: _guarded_builtin(name, limit) for name in _BUILTIN_NAMES}

    def _refuse(self, module: str, name: str, why: str) -> UnsafePickleError:
        return UnsafePickleError(
            f"{self.source}: refused global '{module}.{name}' ({why}); only numpy arrays and plain "
            "containers can be loaded from an untrusted pickle — nothing from this file was executed"
        )

    def find_class(self, module: str, name: str) -> Any:
        if "." in name or not name.isidentifier():
            raise self._refuse(module, name, "dotted or malformed names are never resolved")
        key = (module, name)
        if key in _BUILTINS:
            return self.builtins[name]
        if key in _GLOBALS:
            return _GLOBALS[key]()
        if key in self.extra:
            return self.extra[key]
        if self.resolve is not None:
            found = self.resolve(module, name)
            if found is not None:
                return found
        raise self._refuse(module, name, "not on the allow-list")

    def persistent_load(self, pid: Any) -> Any:
        raise UnsafePickleError(f"{self.source}: refused a persistent id in the pickle ({pid!r:.60})")


def restricted_loads(
    data: bytes,
    source: str,
    *,
    extra_globals: Mapping[tuple[str, str], Any] | None = None,
    resolve: Callable[[str, str], Any | None] | None = None,
    encoding: str = "latin1",
) -> Any:
    """Unpickle ``data`` resolving only :data:`ALLOWED_GLOBALS` (+ ``extra_globals``, + what ``resolve``
    returns for a non-dotted name; ``None`` refuses), within the size bounds of the module docstring.

    Raises :class:`UnsafePickleError` for a refused global (nothing was called), :class:`PickleSizeError`
    when the pickle would build more than its bytes hold, and ``ValueError`` naming ``source`` for any
    other damage (truncated stream, bad opcodes, failing constructors).
    """
    if not data:
        raise ValueError(f"{source}: empty file (0 bytes), expected a pickle")
    limit = 2 * len(data) + EXPANSION_ALLOWANCE
    _scan(data, source, limit)
    unpickler = _RestrictedUnpickler(
        io.BytesIO(data), source, dict(extra_globals or {}), resolve, encoding, limit
    )
    try:
        loaded = unpickler.load()
    except UnsafePickleError:
        raise
    except _Refusal as err:
        kind = PickleSizeError if err.size else UnsafePickleError
        raise kind(f"{source}: refused: {err}; nothing from this file was converted") from None
    except (RecursionError, MemoryError) as err:
        raise ValueError(f"{source}: cannot unpickle the file ({type(err).__name__})") from err
    except Exception as err:  # corrupt pickles raise many different types
        raise ValueError(f"{source}: cannot unpickle the file ({type(err).__name__}: {err})") from err
    try:
        return _Walk(source, limit).run(loaded)
    except UnsafePickleError:
        raise
    except _Refusal as err:
        kind = PickleSizeError if err.size else UnsafePickleError
        raise kind(f"{source}: refused: {err}; nothing from this file was converted") from None
    except Exception as err:
        raise ValueError(f"{source}: cannot unpickle the file ({type(err).__name__}: {err})") from err


def restricted_load(
    path: str | os.PathLike[str],
    *,
    extra_globals: Mapping[tuple[str, str], Any] | None = None,
    resolve: Callable[[str, str], Any | None] | None = None,
    encoding: str = "latin1",
) -> Any:
    """:func:`restricted_loads` of the bytes of ``path`` (errors name the file)."""
    path = Path(path)
    return restricted_loads(
        path.read_bytes(), str(path), extra_globals=extra_globals, resolve=resolve, encoding=encoding
    )
