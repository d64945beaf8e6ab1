"""Device fakes: real implementations of the devices' wire protocols, on loopback or a
virtual CAN bus, with fault injection (``faults``)."""

from acquisition.fakes import faults, netcan, netft

__all__ = ["faults", "netcan", "netft"]
