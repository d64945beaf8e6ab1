"""Device drivers behind one small base; importing this package registers every driver."""

from acquisition.drivers import camera, dvrk, netcan, netft

__all__ = ["camera", "dvrk", "netcan", "netft"]
