"""The driver contract, run against the OpenCV camera driver (a video file) and the simulated
camera ("sim", a published feed of a simulated clip)."""

from __future__ import annotations

import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from functools import cache
from pathlib import Path

import cv2
import numpy as np

from acquisition.drivers.sim_camera import published_feed
from acquisition.fakes.camera import SimCameraFeed
from acquisition.sim import SimulatedClip, simulate_clip
from schemas.conditions import ClipName
from schemas.rig import CameraSettings
from tests.acquisition.drivers.contract import DriverCase, DriverContract


@contextmanager
def _video_file() -> Iterator[CameraSettings]:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "camera.avi"
        writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (160, 90))
        for i in range(90):  # 3 s: longer than the contract's reading
            writer.write(np.full((90, 160, 3), (7 * i) % 256, dtype=np.uint8))
        writer.release()
        yield CameraSettings(driver="opencv", source=str(path), width=160, height=90)


def _absent_file() -> tuple[CameraSettings, str]:
    missing = "/nonexistent/forcekit-camera.avi"
    return CameraSettings(driver="opencv", source=missing), missing


OPENCV_CASE = DriverCase(id="opencv", device=_video_file, absent=_absent_file, rate_hz=30.0)


@cache
def _clip() -> SimulatedClip:
    return simulate_clip(
        ClipName.parse("C_M1_T1_09"), seed=1, clip_seconds=3.0, image_size=(64, 36)
    )


@contextmanager
def _sim_feed() -> Iterator[CameraSettings]:
    with published_feed("contract-cam", SimCameraFeed(_clip())):
        yield CameraSettings(driver="sim", source="contract-cam", width=64, height=36)


def _absent_feed() -> tuple[CameraSettings, str]:
    return CameraSettings(driver="sim", source="no-such-feed"), "no-such-feed"


SIM_CASE = DriverCase(id="sim", device=_sim_feed, absent=_absent_feed, rate_hz=30.0)


class TestOpenCVCameraContract(DriverContract, case=OPENCV_CASE): ...


class TestSimCameraContract(DriverContract, case=SIM_CASE): ...
