"""Threads and sockets a piece of code left behind: the check of ``forcekit_rig`` (and of
forcekit's own suite), comparing the process's state before and after."""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

import psutil

#: How long stopped code gets to let its threads end and sockets close, s.
SETTLE_S = 2.0


def sockets() -> set[tuple[object, ...]]:
    """The process's open sockets (fd, family, type, local address)."""
    proc = psutil.Process()
    return {(c.fd, c.family, c.type, c.laddr) for c in proc.net_connections(kind="all")}


def threads() -> set[threading.Thread]:
    """The process's live threads that Python started.

    A thread a native library started (a Rust or C++ worker pool, such as the Foxglove SDK's
    runtime) shows up as a ``_DummyThread`` the first time it calls into Python, for instance
    to log, and stays listed for the process's life: Python can neither join nor stop it, so
    it is not counted as left behind by the code under test.
    """
    return {
        t
        for t in threading.enumerate()
        if t.is_alive() and not isinstance(t, threading._DummyThread)
    }


@dataclass(frozen=True)
class Snapshot:
    """Threads and sockets at one moment (take it before the code under test starts)."""

    threads: frozenset[threading.Thread]
    sockets: frozenset[tuple[object, ...]]

    @classmethod
    def take(cls) -> Snapshot:
        """The process's threads and sockets now."""
        return cls(frozenset(threads()), frozenset(sockets()))

    def leaks(self, settle_s: float = SETTLE_S) -> str:
        """What was started since and is still there after ``settle_s``; empty when nothing."""
        deadline = time.monotonic() + settle_s
        while True:
            extra_threads = threads() - self.threads
            extra_sockets = sockets() - self.sockets
            if not extra_threads and not extra_sockets:
                return ""
            if time.monotonic() > deadline:
                break
            time.sleep(0.05)
        problems = []
        if extra_threads:
            problems.append("threads left running: " + ", ".join(t.name for t in extra_threads))
        if extra_sockets:
            problems.append(f"sockets left open: {sorted(map(str, extra_sockets))}")
        return "; ".join(problems)
