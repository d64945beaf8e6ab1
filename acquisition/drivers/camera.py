"""A camera through OpenCV's ``VideoCapture`` (device index, V4L2 path, GStreamer or FFmpeg URL,
or a video file).

V4L2 gives a buffer timestamp through ``CAP_PROP_POS_MSEC`` and no frame counter, so the driver
counts frames itself and infers lost ones from the timestamps: a gap of more than 1.5 frame
periods between consecutive device timestamps counts ``round(gap / period) − 1`` frames as
dropped (``Frame.dropped_before``), and the frame index skips them, so it stays the device's
frame number. Backends that give no timestamp (``POS_MSEC`` ≤ 0 and never increasing) leave
``device_time_s`` as ``None`` and drops undetected.

Frames are returned raw (BGR); the recorder encodes them off the reader's thread. A video file
is played in real time, paced by its own timestamps, so recording a file behaves like a camera.
"""

from __future__ import annotations

import os
import time
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from acquisition.clock import HostClock
from acquisition.drivers.base import Driver, Frame, Sample, register_driver
from acquisition.errors import DeviceConnectionError
from schemas.rig import CameraSettings


class FrameClock:
    """Frame numbering and drop detection from device timestamps (seconds, device domain)."""

    def __init__(self, rate_hz: float) -> None:
        self.period_s = 1.0 / rate_hz
        self.next_index = 0
        self.last_time_s: float | None = None

    def advance(self, device_time_s: float | None) -> tuple[int, int]:
        """``(frame_index, dropped_before)`` of a frame stamped ``device_time_s``."""
        dropped = 0
        if device_time_s is not None and self.last_time_s is not None:
            gap = (device_time_s - self.last_time_s) / self.period_s
            if gap > 1.5:
                dropped = round(gap) - 1
        if device_time_s is not None:
            self.last_time_s = device_time_s
        index = self.next_index + dropped
        self.next_index = index + 1
        return index, dropped


@register_driver
class CameraDriver(Driver[CameraSettings]):
    """OpenCV ``VideoCapture`` on ``settings.source``; one raw ``Frame`` per read."""

    name = "opencv"
    device = "camera"

    def __init__(self, settings: CameraSettings, clock: HostClock) -> None:
        super().__init__(settings, clock)
        self._cap: Any = None
        self._frames = FrameClock(settings.rate_hz)
        self._is_file = isinstance(settings.source, str) and os.path.isfile(settings.source)
        self._play_start: float | None = None
        self._first_time_s: float | None = None
        self._pending: list[Sample | Frame] = []
        self._ended = False
        self.backend = ""

    def address(self) -> str:
        return f"opencv:{self.settings.source}"

    def _open(self) -> None:
        cap = cv2.VideoCapture(self.settings.source)
        self._cap = cap
        if not cap.isOpened():
            raise DeviceConnectionError(f"{self.describe()}: VideoCapture could not open it")
        if not self._is_file:
            cap.set(cv2.CAP_PROP_FRAME_WIDTH, float(self.settings.width))
            cap.set(cv2.CAP_PROP_FRAME_HEIGHT, float(self.settings.height))
            cap.set(cv2.CAP_PROP_FPS, float(self.settings.rate_hz))
        try:
            self.backend = str(cap.getBackendName())
        except cv2.error:
            self.backend = ""
        ok, _ = cap.read()  # proof of life, not delivered (so every frame is stamped after open)
        if not ok:
            raise DeviceConnectionError(f"{self.describe()}: opened, but delivered no frame")
        if self._is_file:
            cap.set(cv2.CAP_PROP_POS_FRAMES, 0.0)  # a file starts again from its first frame

    def _device_time(self) -> float | None:
        # 0 after the first frame (or negative) means the backend gives no timestamps.
        msec = float(self._cap.get(cv2.CAP_PROP_POS_MSEC))
        if msec < 0.0 or (msec == 0.0 and self._frames.next_index > 0):
            return None
        return msec / 1000.0

    def _grab(self) -> Frame | None:
        ok, image = self._cap.read()
        host_ns = self.clock.now_ns()
        if not ok or image is None:
            return None
        image = np.ascontiguousarray(image, dtype=np.uint8)
        if image.ndim == 2:
            image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
        device_time = self._device_time()
        index, dropped = self._frames.advance(device_time)
        self.counters.add(received=1, dropped=dropped)
        typed: npt.NDArray[np.uint8] = image
        return Frame(typed, index, device_time, host_ns, dropped)

    def _pace(self, frame: Frame, timeout_s: float) -> bool:
        """For a video file, wait until the frame's time has come; False if not within
        ``timeout_s`` (the frame is kept for the next read)."""
        if not self._is_file or frame.device_time_s is None:
            return True
        now = time.monotonic()
        if self._play_start is None or self._first_time_s is None:
            self._play_start, self._first_time_s = now, frame.device_time_s
            return True
        due = self._play_start + (frame.device_time_s - self._first_time_s)
        wait = due - now
        if wait > timeout_s:
            time.sleep(max(timeout_s, 0.0))
            return False
        if wait > 0:
            time.sleep(wait)
        return True

    def _recv(self, timeout_s: float) -> list[Sample | Frame]:
        if not self._pending:
            if self._ended:
                time.sleep(max(timeout_s, 0.0))
                return []
            frame = self._grab()
            if frame is None:
                if self._is_file:
                    self._ended = True  # end of the file: the stream falls silent
                else:
                    time.sleep(min(max(timeout_s, 0.0), 0.01))
                return []
            self._pending.append(frame)
        head = self._pending[0]
        if not isinstance(head, Frame) or self._pace(head, timeout_s):
            out, self._pending = self._pending, []
            return out
        return []

    def _close(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None
