"""What a session file is called and what it says it is (``docs/session-file.md``).

A session is written to ``NAME.mcap.partial`` and renamed to ``NAME.mcap`` when it ends, so a
file with the final name is always a finished one; the MCAP header's profile is ``forcekit``.
"""

from __future__ import annotations

import shutil
from pathlib import Path

PARTIAL_SUFFIX = ".partial"
"""Appended to a session's name while it is being written (or after a crash)."""
PROFILE = "forcekit"
"""The MCAP header's profile of every session file."""
MCAP_SUFFIX = ".mcap"


def partial_path(path: Path) -> Path:
    """Where the session ``path`` is written while it is open."""
    return path.with_name(path.name + PARTIAL_SUFFIX)


def free_space(path: Path) -> str:
    """``N MiB free on DIR`` for the folder of ``path`` (or why it is unknown)."""
    folder = path.parent
    try:
        free = shutil.disk_usage(folder).free
    except OSError:
        return f"free space on {folder} unknown"
    return f"{free / 2**20:.1f} MiB free on {folder}"
