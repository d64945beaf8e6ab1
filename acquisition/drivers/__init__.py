"""Device drivers behind one small base; importing this package registers every driver."""

from acquisition.drivers import netcan, netft

__all__ = ["netcan", "netft"]
