"""Device fakes: real implementations of the devices' wire protocols, on loopback or a
virtual CAN bus, with fault injection (``faults``), and the simulated camera's feed.
``acquisition.fakes.rig`` (all fakes of a session) is imported on its own: it
also runs as the fakes' child process (``python -m acquisition.fakes.rig``)."""

from acquisition.fakes import camera, dvrk, faults, netcan, netft

__all__ = ["camera", "dvrk", "faults", "netcan", "netft"]
