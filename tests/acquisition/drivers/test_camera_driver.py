"""The OpenCV camera driver on a small video file, and drop detection from timestamps."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from acquisition.clock import HostClock
from acquisition.drivers.base import Frame
from acquisition.drivers.camera import CameraDriver, FrameClock
from acquisition.errors import AcquisitionError, DeviceConnectionError
from schemas.rig import CameraSettings


def write_video(path: Path, n: int, fps: float = 30.0) -> None:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (160, 90))
    if not writer.isOpened():
        pytest.skip("this OpenCV build cannot write MJPG/AVI")
    for i in range(n):
        image = np.full((90, 160, 3), 10 * i % 256, dtype=np.uint8)
        cv2.putText(image, str(i), (10, 60), cv2.FONT_HERSHEY_SIMPLEX, 1.5, (255, 255, 255), 2)
        writer.write(image)
    writer.release()


def settings_for(source: str | int) -> CameraSettings:
    return CameraSettings(driver="opencv", source=source, width=160, height=90)


def test_reads_every_frame_of_a_file_in_order(tmp_path: Path) -> None:
    path = tmp_path / "clip.avi"
    write_video(path, 12)
    frames: list[Frame] = []
    with CameraDriver(settings_for(str(path)), HostClock()) as cam:
        assert cam.is_open and str(path) in cam.describe()
        for _ in range(40):
            frames.extend(f for f in cam.read(0.1) if isinstance(f, Frame))
            if len(frames) == 12:
                break
        assert cam.read(0.01) == []  # the end of the file: silent, not an error
    assert [f.frame_index for f in frames] == list(range(12))
    assert all(f.image.shape == (90, 160, 3) and f.image.dtype == np.uint8 for f in frames)
    times = [f.device_time_s for f in frames]
    assert all(t is not None for t in times)
    steps = np.diff(np.array(times, dtype=float))
    assert np.allclose(steps, 1 / 30, atol=2e-3)
    assert sum(f.dropped_before for f in frames) == 0
    host = [f.host_time_ns for f in frames]
    assert (host[-1] - host[0]) / 1e9 >= 0.3  # paced like a camera (11 periods ≈ 0.37 s)
    assert cam.counters.snapshot() == (12, 0, 0)


def test_missing_source_refuses_to_open(tmp_path: Path) -> None:
    missing = str(tmp_path / "nothing.avi")
    cam = CameraDriver(settings_for(missing), HostClock())
    with pytest.raises(DeviceConnectionError, match=r"nothing\.avi"):
        cam.open()
    cam.close()
    with pytest.raises(AcquisitionError):
        cam.read(0.01)


def test_frame_clock_infers_drops_from_timestamps() -> None:
    clock = FrameClock(30.0)
    period = 1 / 30
    out = [
        clock.advance(t)
        for t in (0.0, period, 2 * period, 5 * period, 5.6 * period + 0.001, 7 * period)
    ]
    assert out == [(0, 0), (1, 0), (2, 0), (5, 2), (6, 0), (7, 0)]


def test_frame_clock_without_timestamps_counts_only() -> None:
    clock = FrameClock(30.0)
    assert [clock.advance(None) for _ in range(3)] == [(0, 0), (1, 0), (2, 0)]
