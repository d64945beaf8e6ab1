"""Suite-wide fixtures: every test must leave no thread or socket of its own behind; the
fixtures of forcekit's pytest plugin (``forcekit_pytest``) are available everywhere."""

from __future__ import annotations

import os
from collections.abc import Iterator

import pytest

from forcekit_pytest.leaks import Snapshot

os.environ.setdefault("HF_DATASETS_OFFLINE", "1")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

#: The name the ``pytest11`` entry point registers the plugin under.
PLUGIN_NAME = "forcekit"


@pytest.fixture(autouse=True)
def no_leaks(request: pytest.FixtureRequest) -> Iterator[None]:
    """Fail a test that leaves a thread running or a socket open (sockets, threads, writers)."""
    if request.node.get_closest_marker("allow_leaks"):
        yield
        return
    before = Snapshot.take()
    yield
    leaks = before.leaks()
    if leaks:
        pytest.fail(leaks)


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "allow_leaks: the test may leave threads (libraries' pools)")
    # Installed forcekit registers the plugin through its entry point; a checkout run without
    # that metadata (PYTHONPATH) registers the same module here, once.
    if not config.pluginmanager.has_plugin(PLUGIN_NAME):
        import forcekit_pytest.plugin

        config.pluginmanager.register(forcekit_pytest.plugin, PLUGIN_NAME)
