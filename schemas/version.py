"""The installed forcekit version, as sessions, datasets and training runs record it."""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

#: What ``software_version`` says when forcekit runs from a tree that is not installed.
UNKNOWN_VERSION = "0+unknown"


def software_version() -> str:
    """The installed forcekit distribution's version, or ``UNKNOWN_VERSION``."""
    try:
        return version("forcekit")
    except PackageNotFoundError:
        return UNKNOWN_VERSION
