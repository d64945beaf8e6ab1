"""The leak check: threads Python started and left running count, a native library's do not."""

from __future__ import annotations

import _thread
import threading

from forcekit_pytest.leaks import Snapshot


def test_a_python_thread_left_running_is_a_leak() -> None:
    before = Snapshot.take()
    stop = threading.Event()
    worker = threading.Thread(target=stop.wait, name="left-behind", daemon=True)
    worker.start()
    try:
        assert "threads left running: left-behind" in before.leaks(settle_s=0.1)
    finally:
        stop.set()
        worker.join()
    assert before.leaks(settle_s=0.1) == ""


def test_a_foreign_thread_that_called_into_python_is_not_a_leak() -> None:
    """A thread not started by ``threading`` (as a native runtime's workers are) becomes a
    ``_DummyThread`` when it calls into Python, and stays listed for as long as it lives."""
    before = Snapshot.take()
    seen = threading.Event()
    stop = threading.Event()

    def foreign() -> None:
        threading.current_thread()  # registers the dummy, as a log call from native code does
        seen.set()
        stop.wait()

    _thread.start_new_thread(foreign, ())
    try:
        assert seen.wait(5)
        assert any(isinstance(t, threading._DummyThread) for t in threading.enumerate())
        assert before.leaks(settle_s=0.1) == ""
    finally:
        stop.set()
