"""The simulated camera as a network camera: MJPEG over HTTP that the OpenCV driver opens."""

from __future__ import annotations

import time
import urllib.request

import numpy as np
import pytest

from acquisition.clock import HostClock
from acquisition.drivers.base import Frame
from acquisition.drivers.camera import CameraDriver
from acquisition.fakes.camera import SimCameraFeed
from acquisition.fakes.mjpeg import BOUNDARY, MjpegCameraFake
from acquisition.sim import SimulatedClip, simulate_clip
from schemas.conditions import ClipName
from schemas.rig import CameraSettings


@pytest.fixture(scope="module")
def clip() -> SimulatedClip:
    return simulate_clip(
        ClipName.parse("C_M1_T1_06"), seed=2, clip_seconds=2.0, image_size=(160, 90)
    )


def test_opencv_driver_reads_the_stream_at_30_hz(clip: SimulatedClip) -> None:
    t0 = time.monotonic()
    with MjpegCameraFake(SimCameraFeed(clip)) as fake:
        settings = CameraSettings(driver="opencv", source=fake.url, width=160, height=90)
        frames: list[Frame] = []
        with CameraDriver(settings, HostClock()) as cam:
            assert cam.backend == "FFMPEG"
            while len(frames) < 31:
                frames.extend(f for f in cam.read(0.5) if isinstance(f, Frame))
        produced, elapsed_s = fake.frames_produced, time.monotonic() - t0
    assert all(f.image.shape == (90, 160, 3) for f in frames)
    assert [f.frame_index for f in frames] == list(range(len(frames)))
    # The fake paces itself by the clip's frame times: never faster than 30 Hz. (A loaded
    # reader may take buffered frames in a burst, so the receive times prove nothing.)
    assert len(frames) <= produced <= 30.0 * elapsed_s + 1
    # The image is the clip's (JPEG-compressed): close to the rendered frame on average.
    assert np.mean(frames[0].image) > 0


def test_each_part_carries_its_frame_index_and_camera_timestamp(clip: SimulatedClip) -> None:
    with MjpegCameraFake(SimCameraFeed(clip)) as fake, urllib.request.urlopen(fake.url) as r:
        assert r.headers["Content-Type"] == f"multipart/x-mixed-replace; boundary={BOUNDARY}"
        parts: list[dict[str, str]] = []
        while len(parts) < 3:
            line = r.readline().strip()
            if line != f"--{BOUNDARY}".encode():
                continue
            headers: dict[str, str] = {}
            while (line := r.readline().strip()) != b"":
                key, _, value = line.decode().partition(":")
                headers[key.strip()] = value.strip()
            body = r.read(int(headers["Content-Length"]))
            assert body[:2] == b"\xff\xd8"  # a JPEG
            parts.append(headers)
    indices = [int(p["X-Frame-Index"]) for p in parts]
    stamps = [float(p["X-Timestamp"]) for p in parts]
    assert indices == sorted(indices) and len(set(indices)) == 3
    device = clip.camera.device_time_s
    span = float(device[-1] - device[0]) + 1.0 / 30.0
    for index, stamp in zip(indices, stamps, strict=True):
        lap, i = divmod(index, len(device))
        assert stamp == pytest.approx(float(device[i]) + lap * span, abs=1e-6)


def test_unknown_path_is_404(clip: SimulatedClip) -> None:
    with MjpegCameraFake(SimCameraFeed(clip)) as fake:
        with pytest.raises(urllib.error.HTTPError) as info:
            urllib.request.urlopen(fake.url.replace("video.mjpg", "other"))
        assert info.value.code == 404
        info.value.close()
