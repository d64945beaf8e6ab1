"""The simulated rig's error: part of the acquisition package's single exception root."""

from __future__ import annotations

from acquisition.errors import AcquisitionError


class SimulationError(AcquisitionError, ValueError):
    """The simulation was asked for something it cannot produce (bad argument, unreachable pose)."""
