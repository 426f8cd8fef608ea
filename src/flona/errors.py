"""Bad input and the boundary every command runs behind.

Bad input (a config value, a missing or corrupt file, a checkpoint of the wrong kind, a split without
episodes) raises a ``FlonaError``. A command behind the boundary (``entry_point``; ``flona.config.hydra_main``
for the Hydra commands) ends such a run with one line ``error: <message>`` on stderr and exit status 2, as
it does for Hydra's own errors in the command line (an unknown experiment or key, a malformed override).
``HYDRA_FULL_ERROR=1`` shows their traceback instead. Any other exception is a bug and keeps its traceback.
"""

from __future__ import annotations

import functools
import os
import re
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

FULL_ERROR_VAR = "HYDRA_FULL_ERROR"
_PASS_THROUGH_VAR = "FLONA_HYDRA_PASS_THROUGH"  # set while Hydra passes exceptions on to the boundary
BAD_INPUT_STATUS = 2


class FlonaError(Exception):
    """Bad input the user can fix; the message says what is wrong, which file or key, and what to do."""


class ConfigError(FlonaError, ValueError):
    """A config value (or a combination of values) that cannot work."""


class DatasetError(FlonaError, ValueError):
    """A dataset file or folder is missing or malformed."""


class CheckpointError(FlonaError, ValueError):
    """A checkpoint that is missing, unreadable, or of another kind than the run needs."""


def _in_section(where: str, exc: BaseException) -> str:
    """``exc``'s message on one line, prefixed with ``where`` unless it starts with it."""
    message = _one_line(str(exc))
    return message if re.match(rf"\W*{re.escape(where)}\b", message) else f"{where}: {message}"


@contextmanager
def config_errors(where: str, *kinds: type[BaseException]) -> Iterator[None]:
    """Turn the ``ValueError`` (and ``kinds``) that building a component from the config section ``where``
    raises into a ``ConfigError`` naming ``where``; Hydra's instantiation errors are unwrapped the same way."""
    from hydra.errors import InstantiationException

    try:
        yield
    except FlonaError:
        raise
    except InstantiationException as exc:
        cause = exc.__cause__
        if isinstance(cause, FlonaError):
            raise cause from None
        wrong_call = isinstance(cause, TypeError) and re.search(r"unexpected keyword|required positional", str(cause))
        if isinstance(cause, (ValueError, ImportError, *kinds)) or wrong_call or cause is None:
            raise ConfigError(_in_section(where, cause if cause is not None else exc)) from exc
        raise
    except (ValueError, *kinds) as exc:
        raise ConfigError(_in_section(where, exc)) from exc


def _one_line(text: str) -> str:
    """Hydra's multi-line messages on one line: a line ending in ':' introduces a list joined by commas."""
    parts: list[str] = []
    listing = False
    for line in (raw.strip() for raw in text.splitlines()):
        if not line:
            listing = False
            continue
        if line.startswith(("Config search path", "provider=")):
            break
        if listing:
            parts[-1] += (" " if parts[-1].endswith(":") else ", ") + line
        else:
            parts.append(line)
            listing = line.endswith(":")
    return "; ".join(p.rstrip(".;") for p in parts)


def describe(exc: BaseException) -> str | None:
    """The message to end a run with if ``exc`` is bad input, else None (a bug: keep the traceback)."""
    from hydra.errors import CompactHydraException, InstantiationException
    from omegaconf.errors import InterpolationResolutionError, MissingMandatoryValue

    if isinstance(exc, FlonaError):
        return str(exc)
    if isinstance(exc, InstantiationException):  # built outside config_errors: only flona's own errors
        return str(exc.__cause__) if isinstance(exc.__cause__, FlonaError) else None
    if isinstance(exc, (MissingMandatoryValue, InterpolationResolutionError)):  # a value left out, a bad ${...}
        first = str(exc).strip().splitlines()[0]
        return f"{exc.full_key}: {first}" if exc.full_key and exc.full_key not in first else first
    if isinstance(exc, CompactHydraException):  # the command line: unknown experiment or key, bad syntax
        message = _one_line(str(exc))
        cause = exc.__cause__
        if cause is not None and str(cause).strip():
            message += f" ({str(cause).strip().splitlines()[0]})"
        return message
    return None


def full_error_requested() -> bool:
    """Whether the user asked for tracebacks (``HYDRA_FULL_ERROR=1``), not the boundary on their behalf."""
    return os.environ.get(FULL_ERROR_VAR) == "1" and os.environ.get(_PASS_THROUGH_VAR) != "1"


@contextmanager
def _hydra_passes_exceptions() -> Iterator[None]:
    """Hydra prints and exits on its own unless ``HYDRA_FULL_ERROR=1``: set it (and mark that it is ours, for
    the processes a run starts, such as DDP ranks) so that exceptions reach the boundary."""
    saved = {k: os.environ.get(k) for k in (FULL_ERROR_VAR, _PASS_THROUGH_VAR)}
    if saved[FULL_ERROR_VAR] != "1":
        os.environ[FULL_ERROR_VAR] = os.environ[_PASS_THROUGH_VAR] = "1"
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


@contextmanager
def boundary() -> Iterator[None]:
    """End bad input raised inside with ``error: <message>`` on stderr and ``SystemExit(2)``; anything else
    (and everything with ``HYDRA_FULL_ERROR=1``) propagates with its traceback."""
    full = full_error_requested()
    try:
        yield
    except Exception as exc:
        message = describe(exc)
        if message is None or full:
            raise
        print(f"error: {message}", file=sys.stderr, flush=True)
        raise SystemExit(BAD_INPUT_STATUS) from None


def entry_point(main: Callable[..., Any]) -> Callable[..., Any]:
    """Run a command's ``main`` behind the boundary; around a ``@hydra.main`` function it also catches
    Hydra's own errors in the command line (``flona.config.hydra_main`` puts the run itself behind one too,
    so that Hydra adds nothing to the error line)."""

    @functools.wraps(main)
    def run(*args: Any, **kwargs: Any) -> Any:
        try:
            with boundary(), _hydra_passes_exceptions():
                return main(*args, **kwargs)
        except BrokenPipeError:
            # whoever read stdout stopped (`... | head`): end quietly, as other command-line tools do; stdout
            # goes to devnull so that the interpreter's own flush at exit does not fail again
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            raise SystemExit(1) from None

    return run
