"""Suite-wide fixtures: every test must leave no thread or socket of its own behind."""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Iterator

import psutil
import pytest

os.environ.setdefault("HF_DATASETS_OFFLINE", "1")
os.environ.setdefault("HF_HUB_OFFLINE", "1")


def _sockets() -> set[tuple[object, ...]]:
    proc = psutil.Process()
    return {(c.fd, c.family, c.type, c.laddr) for c in proc.net_connections(kind="all")}


def _threads() -> set[threading.Thread]:
    return {t for t in threading.enumerate() if t.is_alive()}


@pytest.fixture(autouse=True)
def no_leaks(request: pytest.FixtureRequest) -> Iterator[None]:
    """Fail a test that leaves a thread running or a socket open (sockets, threads, writers)."""
    if request.node.get_closest_marker("allow_leaks"):
        yield
        return
    threads_before = _threads()
    sockets_before = _sockets()
    yield
    deadline = time.monotonic() + 2.0
    while True:
        extra_threads = _threads() - threads_before
        extra_sockets = _sockets() - sockets_before
        if not extra_threads and not extra_sockets:
            return
        if time.monotonic() > deadline:
            break
        time.sleep(0.05)
    problems = []
    if extra_threads:
        problems.append("threads left running: " + ", ".join(t.name for t in extra_threads))
    if extra_sockets:
        problems.append(f"sockets left open: {sorted(map(str, extra_sockets))}")
    pytest.fail("; ".join(problems))


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "allow_leaks: the test may leave threads (libraries' pools)")
