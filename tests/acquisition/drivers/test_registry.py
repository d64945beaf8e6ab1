"""The driver registry: every built-in driver registered by importing the package, and a driver
module that cannot be imported is an error, not a driver silently missing."""

from __future__ import annotations

import subprocess
import sys

from acquisition.drivers.base import DRIVERS
from acquisition.recording.session_setup import load_builtin_drivers


def test_every_builtin_driver_is_registered() -> None:
    load_builtin_drivers()
    assert {"netft", "netcan", "dvrk", "opencv", "sim"} <= set(DRIVERS)
    for name in ("opencv", "sim"):
        assert not DRIVERS[name].__module__.startswith("acquisition.fakes")


def test_a_driver_module_that_fails_to_import_raises() -> None:
    # python-can made unimportable: the Net CANbus driver cannot load, so loading must fail.
    code = (
        "import sys; sys.modules['can'] = None\n"
        "from acquisition.recording.session_setup import load_builtin_drivers\n"
        "load_builtin_drivers()\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False
    )
    assert proc.returncode != 0
    assert "ModuleNotFoundError" in proc.stderr and "drivers/netcan.py" in proc.stderr
