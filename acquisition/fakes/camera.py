"""The simulated rig's camera: rendered frames of a simulated clip, delivered in real time.

A camera is not a network device, so its fake is a driver (``"sim"``, device ``camera``) that
gives exactly what the OpenCV driver gives: raw BGR ``Frame`` objects with a frame counter,
the device's timestamp (the clip's camera clock) and dropped-frame detection from timestamps.
It finds its clip through a named *feed*, as python-can's ``virtual`` interface finds its bus by
channel name: a simulated rig publishes a feed under a name and the rig configuration's
``[camera] source`` names it.

Frames are due at the clip's frame times (30 Hz with the clip's jitter) from the feed's start;
the clip loops. A frame more than ``max_late_s`` late is skipped, as a camera's ring buffer
overwrites what nobody read, so the driver reports it dropped. Silence windows of the feed's
``FaultPlan`` deliver no frames (also reported dropped).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

import cv2
import numpy as np
import numpy.typing as npt

from acquisition.clock import HostClock
from acquisition.drivers.base import Driver, Frame, Sample, register_driver
from acquisition.drivers.camera import FrameClock
from acquisition.errors import DeviceConnectionError
from acquisition.fakes.faults import FaultInjector, FaultPlan
from acquisition.sim.clip import SimulatedClip
from schemas.rig import CameraSettings


@dataclass
class SimCameraFeed:
    """A clip's camera, playing from ``start_monotonic_s`` (``time.monotonic()`` seconds)."""

    clip: SimulatedClip
    start_monotonic_s: float = field(default_factory=time.monotonic)
    loop: bool = True
    faults: FaultPlan | None = None
    max_late_s: float = 1.0

    @property
    def loop_period_s(self) -> float:
        """How long one pass of the clip lasts, s."""
        t = self.clip.camera.t_s
        period = float(np.median(np.diff(t))) if len(t) > 1 else 1.0 / 30.0
        return max(float(self.clip.truth.clip_seconds), float(t[-1]) + period)


_FEEDS: dict[str, SimCameraFeed] = {}
_FEEDS_LOCK = threading.Lock()


@contextmanager
def published_feed(name: str, feed: SimCameraFeed) -> Iterator[SimCameraFeed]:
    """Make ``feed`` available to ``sim`` camera drivers whose source is ``name``."""
    with _FEEDS_LOCK:
        if name in _FEEDS:
            raise DeviceConnectionError(f"simulated camera feed {name!r} is already published")
        _FEEDS[name] = feed
    try:
        yield feed
    finally:
        with _FEEDS_LOCK:
            _FEEDS.pop(name, None)


def find_feed(name: str) -> SimCameraFeed | None:
    """The feed published as ``name``, if any."""
    with _FEEDS_LOCK:
        return _FEEDS.get(name)


@register_driver
class SimCameraDriver(Driver):
    """The camera fake: the OpenCV driver's interface over a published ``SimCameraFeed``."""

    name = "sim"
    device = "camera"

    def __init__(self, settings: CameraSettings, clock: HostClock) -> None:
        super().__init__(settings, clock)
        self.settings: CameraSettings = settings
        self._feed: SimCameraFeed | None = None
        self._frames = FrameClock(settings.rate_hz)
        self._injector: FaultInjector | None = None
        self._i = 0
        self._lap = 0

    def address(self) -> str:
        return f"sim:{self.settings.source}"

    def _open(self) -> None:
        feed = find_feed(str(self.settings.source))
        if feed is None:
            raise DeviceConnectionError(
                f"{self.describe()}: no simulated camera feed of that name (is a simulated "
                "rig running in this process?)"
            )
        if len(feed.clip.camera.t_s) == 0:
            raise DeviceConnectionError(f"{self.describe()}: the clip has no camera frames")
        self._feed = feed
        self._injector = FaultInjector(feed.faults or FaultPlan())
        # Join the feed where it is now, not at its first frame.
        self._seek(time.monotonic())

    def _frame_time(self, i: int, lap: int) -> float:
        """Seconds of the feed's clock at which frame ``i`` of lap ``lap`` is due."""
        feed = self._feed
        if feed is None:
            return 0.0
        t = feed.clip.camera.t_s
        return float(t[i] - t[0]) + lap * feed.loop_period_s

    def _seek(self, now: float) -> None:
        feed = self._feed
        if feed is None:
            return
        elapsed = max(now - feed.start_monotonic_s, 0.0)
        lap = int(elapsed // feed.loop_period_s) if feed.loop else 0
        t = feed.clip.camera.t_s - feed.clip.camera.t_s[0]
        i = int(np.searchsorted(t, elapsed - lap * feed.loop_period_s))
        self._i, self._lap = i, lap

    def _recv(self, timeout_s: float) -> list[Sample | Frame]:
        feed = self._feed
        if feed is None or self._injector is None:
            return []
        n = len(feed.clip.camera.t_s)
        deadline = time.monotonic() + max(timeout_s, 0.0)
        while True:
            if self._i >= n:
                if not feed.loop:
                    time.sleep(max(deadline - time.monotonic(), 0.0))
                    return []
                self._i, self._lap = 0, self._lap + 1
            t_s = self._frame_time(self._i, self._lap)
            due = feed.start_monotonic_s + t_s
            now = time.monotonic()
            if due > deadline:
                time.sleep(max(deadline - now, 0.0))
                return []
            if due > now:
                time.sleep(due - now)
            i, lap = self._i, self._lap
            self._i += 1
            late = time.monotonic() - due
            if late > feed.max_late_s or self._injector.silence_at(t_s) is not None:
                continue  # overwritten in the camera's buffer, or the camera is silent
            return [self._deliver(feed, i, lap)]

    def _deliver(self, feed: SimCameraFeed, i: int, lap: int) -> Frame:
        cam = feed.clip.camera
        image: npt.NDArray[np.uint8] = feed.clip.render(i)
        if image.shape[1] != self.settings.width or image.shape[0] != self.settings.height:
            size = (self.settings.width, self.settings.height)
            image = np.asarray(cv2.resize(image, size), dtype=np.uint8)
        host_ns = self.clock.now_ns()
        span = float(cam.device_time_s[-1] - cam.device_time_s[0]) + 1.0 / self.settings.rate_hz
        device_time = float(cam.device_time_s[i]) + lap * span
        index, dropped = self._frames.advance(device_time)
        self.counters.add(received=1, dropped=dropped)
        return Frame(
            np.ascontiguousarray(image, dtype=np.uint8), index, device_time, host_ns, dropped
        )

    def _close(self) -> None:
        self._feed = None
