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
"""

from __future__ import annotations

import builtins
import collections
import copyreg
import io
import os
import pickle
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "ALLOWED_GLOBALS",
    "UnsafePickleError",
    "restricted_load",
    "restricted_loads",
]


class UnsafePickleError(ValueError):
    """A pickle names a global outside the allow-list (the file may try to run code)."""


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


_BUILTIN_NAMES = ("dict", "list", "tuple", "set", "frozenset", "int", "float", "complex", "bool", "str",
                  "bytes", "bytearray", "slice", "range")  # fmt: skip

#: Exact ``(module, name)`` pairs any restricted unpickle may resolve, with how to resolve each.
_GLOBALS: dict[tuple[str, str], Callable[[], Any]] = {
    ("numpy", "ndarray"): lambda: np.ndarray,
    ("numpy", "dtype"): lambda: np.dtype,
    ("_codecs", "encode"): lambda: __import__("_codecs").encode,  # Python 2 byte strings (latin1)
    ("collections", "OrderedDict"): lambda: collections.OrderedDict,
}
for _prefix in ("numpy.core", "numpy._core"):
    _GLOBALS[(f"{_prefix}.multiarray", "_reconstruct")] = _numpy_core("multiarray", "_reconstruct")
    _GLOBALS[(f"{_prefix}.multiarray", "scalar")] = _numpy_core("multiarray", "scalar")
    _GLOBALS[(f"{_prefix}.numeric", "_frombuffer")] = _numpy_core("numeric", "_frombuffer")
for _module in ("builtins", "__builtin__"):
    for _name in _BUILTIN_NAMES:
        _GLOBALS[(_module, _name)] = lambda n=_name: getattr(builtins, n)
ALLOWED_GLOBALS: frozenset[tuple[str, str]] = frozenset(_GLOBALS)

#: Globals needed to rebuild Python-2 style instances of *allowed* classes (MANO's chumpy objects).
RECONSTRUCTOR_GLOBALS: dict[tuple[str, str], Any] = {
    ("copyreg", "_reconstructor"): copyreg._reconstructor,  # type: ignore[attr-defined]
    ("copy_reg", "_reconstructor"): copyreg._reconstructor,  # type: ignore[attr-defined]
    ("builtins", "object"): object,
    ("__builtin__", "object"): object,
}


class _RestrictedUnpickler(pickle.Unpickler):
    def __init__(
        self,
        file: io.BytesIO,
        source: str,
        extra: Mapping[tuple[str, str], Any],
        resolve: Callable[[str, str], Any | None] | None,
        encoding: str,
    ) -> None:
        super().__init__(file, encoding=encoding)
        self.source = source
        self.extra = extra
        self.resolve = resolve

    def _refuse(self, module: str, name: str, why: str) -> UnsafePickleError:
        return UnsafePickleError(
            f"{self.source}: refused global '{module}.{name}' ({why}); only numpy arrays and plain "
            "containers can be loaded from an untrusted pickle — nothing from this file was executed"
        )

    def find_class(self, module: str, name: str) -> Any:
        if "." in name or not name.isidentifier():
            raise self._refuse(module, name, "dotted or malformed names are never resolved")
        key = (module, name)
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
    returns for a non-dotted name; ``None`` refuses).

    Raises :class:`UnsafePickleError` for a refused global (nothing was called) and ``ValueError`` naming
    ``source`` for any other damage (truncated stream, bad opcodes, failing constructors).
    """
    if not data:
        raise ValueError(f"{source}: empty file (0 bytes), expected a pickle")
    unpickler = _RestrictedUnpickler(io.BytesIO(data), source, dict(extra_globals or {}), resolve, encoding)
    try:
        return unpickler.load()
    except UnsafePickleError:
        raise
    except (RecursionError, MemoryError) as err:
        raise ValueError(f"{source}: cannot unpickle the file ({type(err).__name__})") from err
    except Exception as err:  # corrupt pickles raise many different types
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
