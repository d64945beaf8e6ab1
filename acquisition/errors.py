"""Errors of the acquisition package: one root, stdlib bases where the meaning matches.

Errors of the session file the recorder writes (``SessionExistsError``, ``SessionWriteError``)
are ``sessions.errors``'s.
"""

from __future__ import annotations


class AcquisitionError(Exception):
    """Root of every acquisition error; messages name the device, address or file."""


class DeviceError(AcquisitionError):
    """A device misbehaved in a way a driver cannot absorb."""


class DeviceTimeoutError(DeviceError, TimeoutError):
    """A device did not answer in time."""


class DeviceConnectionError(DeviceError, ConnectionError):
    """A device could not be reached at its configured address."""
