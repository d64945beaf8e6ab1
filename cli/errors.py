"""Mapping domain errors to exit codes and one-line messages."""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import typer

from acquisition.errors import AcquisitionError
from schemas.errors import SchemaError
from sessions.errors import RecoveryError, SessionError, SessionExistsError, SessionWriteError

#: Exit codes: 0 ok, 1 unexpected, 2 bad input or contract, 3 acquisition, 4 dataset, 5 model.
EXIT_INPUT = 2
EXIT_ACQUISITION = 3
EXIT_DATASET = 4
EXIT_ESTIMATOR = 5


def _domain_errors() -> list[tuple[type[BaseException], int]]:
    pairs: list[tuple[type[BaseException], int]] = [
        (SchemaError, EXIT_INPUT),
        (AcquisitionError, EXIT_ACQUISITION),
        # Making a session file (recording, simulating, recovering) is acquisition's; reading
        # one is the dataset stage's. The first matching pair wins.
        (SessionExistsError, EXIT_ACQUISITION),
        (SessionWriteError, EXIT_ACQUISITION),
        (RecoveryError, EXIT_ACQUISITION),
        (SessionError, EXIT_DATASET),
    ]
    # Later stages are imported lazily so a broken optional stage never breaks `acq --help`.
    for module, name, code in (
        ("dataset.errors", "DatasetError", EXIT_DATASET),
        ("estimators.errors", "EstimatorError", EXIT_ESTIMATOR),
    ):
        try:
            mod = __import__(module, fromlist=[name])
        except ImportError:
            continue
        exc = getattr(mod, name, None)
        if isinstance(exc, type) and issubclass(exc, BaseException):
            pairs.append((exc, code))
    return pairs


@contextmanager
def domain_errors() -> Iterator[None]:
    """Turn a domain error into ``error: MESSAGE`` on stderr and its exit code."""
    pairs = _domain_errors()
    try:
        yield
    except tuple(p[0] for p in pairs) as exc:
        code = next(c for t, c in pairs if isinstance(exc, t))
        print(f"error: {exc}", file=sys.stderr)
        raise typer.Exit(code) from exc


def fail(message: str, code: int = EXIT_INPUT) -> typer.Exit:
    """Print ``error: message`` and return the ``Exit`` to raise."""
    print(f"error: {message}", file=sys.stderr)
    return typer.Exit(code)


Register = Callable[[typer.Typer], None]
