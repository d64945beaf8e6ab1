"""Errors of the acquisition package: one root, stdlib bases where the meaning matches."""

from __future__ import annotations


class AcquisitionError(Exception):
    """Root of every acquisition error; messages name the device, address or file."""


class SessionExistsError(AcquisitionError, FileExistsError):
    """A session file (or its ``.partial``) already exists; sessions are never overwritten."""


class SessionWriteError(AcquisitionError, OSError):
    """Writing the session file failed (e.g. disk full); what was flushed before is readable."""


class DeviceError(AcquisitionError):
    """A device misbehaved in a way a driver cannot absorb."""


class DeviceTimeoutError(DeviceError, TimeoutError):
    """A device did not answer in time."""


class DeviceConnectionError(DeviceError, ConnectionError):
    """A device could not be reached at its configured address."""
