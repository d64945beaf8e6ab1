"""Device fakes: real implementations of the devices' wire protocols, on loopback or a
virtual CAN bus, with fault injection (``faults``). Importing it registers the ``sim``
camera driver."""

from acquisition.fakes import camera, dvrk, faults, netcan, netft, rig

__all__ = ["camera", "dvrk", "faults", "netcan", "netft", "rig"]
