"""Device drivers behind one small base; importing this package registers every driver.

A driver module that fails to import is an error (a missing dependency names itself), never a
driver silently missing from the registry.
"""

from acquisition.drivers import camera, dvrk, netcan, netft, sim_camera

__all__ = ["camera", "dvrk", "netcan", "netft", "sim_camera"]
