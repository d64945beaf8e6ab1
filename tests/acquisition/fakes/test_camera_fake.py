"""The simulated camera ("sim" driver): rendered frames in real time on the clip's camera clock."""

from __future__ import annotations

import itertools
import time

import numpy as np
import pytest

from acquisition.clock import HostClock
from acquisition.drivers.base import Frame, driver_class
from acquisition.drivers.sim_camera import SimCameraDriver, published_feed
from acquisition.errors import DeviceConnectionError
from acquisition.fakes.camera import SimCameraFeed
from acquisition.fakes.faults import FaultPlan, FaultWindow
from acquisition.sim import SimulatedClip, simulate_clip
from schemas.conditions import ClipName
from schemas.rig import CameraSettings


@pytest.fixture(scope="module")
def clip() -> SimulatedClip:
    return simulate_clip(
        ClipName.parse("C_M1_T1_04"), seed=2, clip_seconds=1.0, image_size=(160, 90)
    )


def sim_settings(name: str, size: tuple[int, int] = (160, 90)) -> CameraSettings:
    return CameraSettings(driver="sim", source=name, width=size[0], height=size[1])


def collect(driver: SimCameraDriver, seconds: float) -> list[Frame]:
    out: list[Frame] = []
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        out.extend(f for f in driver.read(0.05) if isinstance(f, Frame))
    return out


def test_registered_as_sim_camera() -> None:
    assert driver_class("sim") is SimCameraDriver and SimCameraDriver.device == "camera"


def test_delivers_rendered_frames_at_30_hz_and_loops(clip: SimulatedClip) -> None:
    with (
        published_feed("cam-a", SimCameraFeed(clip)),
        SimCameraDriver(sim_settings("cam-a"), HostClock()) as cam,
    ):
        frames = collect(cam, 1.3)  # past the 1 s clip: it loops
    assert 30 < len(frames) <= 30 * 1.3 + 3  # it looped past the 1 s clip, never ran ahead
    assert frames[0].frame_index == 0
    for a, b in itertools.pairwise(frames):
        assert b.frame_index == a.frame_index + 1 + b.dropped_before
    times = np.array([f.device_time_s for f in frames], dtype=float)
    assert np.all(np.diff(times) > 0)
    first = int(np.argmin(np.abs(clip.camera.device_time_s - times[0])))
    assert first <= 2  # joins the feed where it is now: its start
    lap0 = times[times <= clip.camera.device_time_s[-1] + 1e-9]
    assert len(lap0) > 20
    assert all(np.min(np.abs(clip.camera.device_time_s - t)) < 1e-9 for t in lap0)
    assert np.array_equal(frames[0].image, clip.render(first))


def test_resizes_to_the_configured_size(clip: SimulatedClip) -> None:
    with (
        published_feed("cam-b", SimCameraFeed(clip)),
        SimCameraDriver(sim_settings("cam-b", (80, 45)), HostClock()) as cam,
    ):
        frames = collect(cam, 0.15)
    assert frames and frames[0].image.shape == (45, 80, 3)


def test_silence_reports_dropped_frames(clip: SimulatedClip) -> None:
    plan = FaultPlan(silences=(FaultWindow(start_s=0.2, duration_s=0.3),))
    with (
        published_feed("cam-c", SimCameraFeed(clip, faults=plan)),
        SimCameraDriver(sim_settings("cam-c"), HostClock()) as cam,
    ):
        frames = collect(cam, 0.8)
    dropped = sum(f.dropped_before for f in frames)
    assert dropped >= 7  # 0.3 s at 30 Hz = 9 frames silenced
    assert cam.counters.snapshot()[2] == dropped


def test_no_feed_refuses_to_open() -> None:
    cam = SimCameraDriver(sim_settings("nobody"), HostClock())
    with pytest.raises(DeviceConnectionError, match="sim:nobody"):
        cam.open()
