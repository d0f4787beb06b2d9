"""Command-line error reporting shared by the entry points: one short message, no traceback.

A user error (missing data, a bad value, a foreign checkpoint, ...) prints ``<prog>: error: <message>`` on
stderr and exits with status 2 (1 for a run that failed while training). ``HYDRA_FULL_ERROR=1`` re-raises
the exception with its full traceback, as Hydra itself does.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from typing import Any, TypeVar

__all__ = ["ConfigValueError", "check_types", "print_user_error", "report_user_errors", "user_error_types"]

T = TypeVar("T")


class ConfigValueError(ValueError):
    """A config value of the wrong type or out of range; the message names the key and the fix."""


def user_error_types() -> tuple[type[BaseException], ...]:
    """Exception classes that mean "the user asked for something that cannot be done"."""
    types: list[type[BaseException]] = [ValueError, FileNotFoundError, NotADirectoryError, IsADirectoryError,
                                         PermissionError, KeyError]  # fmt: skip
    try:
        from omegaconf.errors import OmegaConfBaseException

        types.append(OmegaConfBaseException)
    except ImportError:  # pragma: no cover
        pass
    try:
        from hydra.errors import HydraException

        types.append(HydraException)
    except ImportError:  # pragma: no cover
        pass
    try:
        from ev2hands.training.module import NonFiniteLossError

        types.append(NonFiniteLossError)
    except ImportError:  # pragma: no cover
        pass
    return tuple(types)


def _message(exc: BaseException) -> str:
    text = str(exc).strip() or type(exc).__name__
    if isinstance(exc, KeyError) and len(exc.args) == 1:
        text = f"missing key {exc.args[0]!r}"
    cause = exc.__cause__
    try:
        from hydra.errors import InstantiationException

        if isinstance(exc, InstantiationException):
            lines = text.splitlines()
            key = next((line.split(":", 1)[1].strip() for line in lines if line.startswith("full_key:")), "")
            detail = f"{type(cause).__name__}: {cause}" if cause is not None else " ".join(lines[1:2])
            text = f"{lines[0].rstrip(':')}: {detail}" + (f" (config key: {key})" if key else "")
    except ImportError:  # pragma: no cover
        pass
    return text


def print_user_error(prog: str, exc: BaseException) -> int:
    """Print ``prog: error: message`` (and how to get the traceback) on stderr; return the exit status:
    1 for a run that failed while training (``NonFiniteLossError``), else 2."""
    from ev2hands.training.module import NonFiniteLossError

    print(f"{prog}: error: {_message(exc)}", file=sys.stderr, flush=True)
    print(f"{prog}: (set HYDRA_FULL_ERROR=1 for the traceback)", file=sys.stderr, flush=True)
    return 1 if isinstance(exc, NonFiniteLossError) else 2


def report_user_errors(prog: str, func: Callable[..., T], *args: Any, **kwargs: Any) -> T:
    """Call ``func``; a user error becomes ``prog: error: message`` on stderr and ``SystemExit``."""
    try:
        return func(*args, **kwargs)
    except user_error_types() as exc:
        if os.environ.get("HYDRA_FULL_ERROR") == "1":
            raise
        raise SystemExit(print_user_error(prog, exc)) from None


def check_types(values: dict[str, Any], spec: dict[str, tuple[type, ...]], where: str = "") -> None:
    """Raise :class:`ConfigValueError` for the first ``key`` whose value has none of ``spec[key]``'s types.

    ``bool`` never counts as ``int``; ``type(None)`` in a spec allows ``null``.
    """
    for key, types in spec.items():
        if key not in values:
            continue
        value = values[key]
        ok = isinstance(value, types) and not (isinstance(value, bool) and bool not in types)
        if not ok:
            names = " or ".join("null" if t is type(None) else t.__name__ for t in types)
            raise ConfigValueError(
                f"{where}{key}={value!r}: expected {names} (for example {key}={_example(types)})"
            )


def _example(types: tuple[type, ...]) -> str:
    if int in types:
        return "0"
    if float in types:
        return "1.0"
    if bool in types:
        return "true"
    return "null"
