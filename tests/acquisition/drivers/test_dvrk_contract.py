"""The driver contract, run against the dVRK driver and its streamer fake."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from functools import cache

from acquisition.fakes.dvrk import DvrkFake
from acquisition.fakes.rig import free_udp_port
from acquisition.sim import SimulatedClip, simulate_clip
from schemas.conditions import ClipName
from schemas.rig import DvrkSettings
from tests.acquisition.drivers.contract import DriverCase, DriverContract


@cache
def _clip() -> SimulatedClip:
    return simulate_clip(
        ClipName.parse("C_M1_T1_08"), seed=1, clip_seconds=3.0, image_size=(32, 18)
    )


@contextmanager
def _device() -> Iterator[DvrkSettings]:
    port = free_udp_port()
    with DvrkFake(_clip(), port=port):
        yield DvrkSettings(driver="dvrk", bind_host="127.0.0.1", port=port)


def _absent() -> tuple[DvrkSettings, str]:
    port = free_udp_port()
    return DvrkSettings(driver="dvrk", bind_host="127.0.0.1", port=port), f"127.0.0.1:{port}"


DVRK_CASE = DriverCase(id="dvrk", device=_device, absent=_absent, rate_hz=200.0)


class TestDvrkContract(DriverContract, case=DVRK_CASE): ...
