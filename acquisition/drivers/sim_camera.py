"""The ``sim`` camera driver: frames of a simulated camera *feed*, delivered in real time.

A simulated camera is not a network device, so the simulated rig does not serve it on a port:
it publishes a feed under a name (as python-can's ``virtual`` interface finds its bus by
channel name) and the rig configuration's ``[camera] source`` names it. The driver gives
exactly what the OpenCV driver gives: raw BGR ``Frame`` objects with a frame counter, the
device's timestamp and dropped-frame detection from timestamps (``FrameClock``).

This module knows feeds only through the ``CameraFeed`` protocol, so drivers never import the
simulation; ``acquisition.fakes.camera.SimCameraFeed`` is the feed of a simulated clip.

Frames are due at the feed's frame times from its start; the feed loops. A frame more than
``max_late_s`` late is skipped, as a camera's ring buffer overwrites what nobody read, so the
driver reports it dropped. A frame inside a silence of the feed is not delivered either.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Protocol, TypeVar

import cv2
import numpy as np
import numpy.typing as npt

from acquisition.clock import HostClock
from acquisition.drivers.base import Driver, Frame, Sample, register_driver
from acquisition.drivers.camera import FrameClock
from acquisition.errors import DeviceConnectionError
from schemas.rig import CameraSettings


class CameraFeed(Protocol):
    """What the ``sim`` driver reads: frame times, device stamps and images of one camera."""

    @property
    def start_monotonic_s(self) -> float:
        """``time.monotonic()`` seconds of the first frame's instant."""

    @property
    def loop(self) -> bool:
        """Whether the feed starts again after its last frame."""

    @property
    def max_late_s(self) -> float:
        """A frame later than this (s) is overwritten before it is read (dropped)."""

    @property
    def loop_period_s(self) -> float:
        """How long one pass of the feed lasts, s."""

    def frame_times_s(self) -> npt.NDArray[np.float64]:
        """Seconds from the feed's start at which each frame of one pass is due (first = 0)."""

    def device_times_s(self) -> npt.NDArray[np.float64]:
        """The camera clock's stamp of each frame of one pass, s."""

    def render(self, i: int) -> npt.NDArray[np.uint8]:
        """Frame ``i`` of the pass, (height, width, 3) BGR."""

    def silent_at(self, t_s: float) -> bool:
        """Whether the camera is silent ``t_s`` seconds after the feed's start."""


_F = TypeVar("_F", bound=CameraFeed)

_FEEDS: dict[str, CameraFeed] = {}
_FEEDS_LOCK = threading.Lock()


@contextmanager
def published_feed(name: str, feed: _F) -> Iterator[_F]:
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


def find_feed(name: str) -> CameraFeed | None:
    """The feed published as ``name``, if any."""
    with _FEEDS_LOCK:
        return _FEEDS.get(name)


@register_driver
class SimCameraDriver(Driver[CameraSettings]):
    """The OpenCV driver's interface over a published ``CameraFeed``."""

    name = "sim"
    device = "camera"

    def __init__(self, settings: CameraSettings, clock: HostClock) -> None:
        super().__init__(settings, clock)
        self._feed: CameraFeed | None = None
        self._times = np.zeros(0)
        self._stamps = np.zeros(0)
        self._frames = FrameClock(settings.rate_hz)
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
        times = np.asarray(feed.frame_times_s(), dtype=np.float64)
        if len(times) == 0:
            raise DeviceConnectionError(f"{self.describe()}: the clip has no camera frames")
        self._feed = feed
        self._times = times
        self._stamps = np.asarray(feed.device_times_s(), dtype=np.float64)
        # Join the feed where it is now, not at its first frame.
        self._seek(time.monotonic())

    def _frame_time(self, i: int, lap: int) -> float:
        """Seconds of the feed's clock at which frame ``i`` of lap ``lap`` is due."""
        period = self._feed.loop_period_s if self._feed is not None else 0.0
        return float(self._times[i]) + lap * period

    def _seek(self, now: float) -> None:
        feed = self._feed
        if feed is None:
            return
        elapsed = max(now - feed.start_monotonic_s, 0.0)
        lap = int(elapsed // feed.loop_period_s) if feed.loop else 0
        i = int(np.searchsorted(self._times, elapsed - lap * feed.loop_period_s))
        self._i, self._lap = i, lap

    def _recv(self, timeout_s: float) -> list[Sample | Frame]:
        feed = self._feed
        if feed is None:
            return []
        n = len(self._times)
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
            if late > feed.max_late_s or feed.silent_at(t_s):
                continue  # overwritten in the camera's buffer, or the camera is silent
            return [self._deliver(feed, i, lap)]

    def _deliver(self, feed: CameraFeed, i: int, lap: int) -> Frame:
        image: npt.NDArray[np.uint8] = feed.render(i)
        if image.shape[1] != self.settings.width or image.shape[0] != self.settings.height:
            size = (self.settings.width, self.settings.height)
            image = np.asarray(cv2.resize(image, size), dtype=np.uint8)
        host_ns = self.clock.now_ns()
        stamps = self._stamps
        span = float(stamps[-1] - stamps[0]) + 1.0 / self.settings.rate_hz
        device_time = float(stamps[i]) + lap * span
        index, dropped = self._frames.advance(device_time)
        self.counters.add(received=1, dropped=dropped)
        return Frame(
            np.ascontiguousarray(image, dtype=np.uint8), index, device_time, host_ns, dropped
        )

    def _close(self) -> None:
        self._feed = None
