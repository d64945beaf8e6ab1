"""The driver contract, run against the dVRK driver and its streamer fake, over every form a
real streamer sends: dVRK 2.3 and 2.4, one datagram per command or packed (before 2022)."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, contextmanager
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


def _device(version: str, packed: bool) -> Callable[[], AbstractContextManager[DvrkSettings]]:
    @contextmanager
    def device() -> Iterator[DvrkSettings]:
        port = free_udp_port()
        with DvrkFake(_clip(), port=port, version=version, packed=packed):
            yield DvrkSettings(driver="dvrk", bind_host="127.0.0.1", port=port, tool="T1")

    return device


def _absent() -> tuple[DvrkSettings, str]:
    port = free_udp_port()
    return DvrkSettings(driver="dvrk", bind_host="127.0.0.1", port=port), f"127.0.0.1:{port}"


def _case(version: str, packed: bool) -> DriverCase:
    name = f"dvrk-{version}" + ("-packed" if packed else "")
    return DriverCase(id=name, device=_device(version, packed), absent=_absent, rate_hz=200.0)


class TestDvrk24Contract(DriverContract, case=_case("2.4", False)): ...


class TestDvrk23Contract(DriverContract, case=_case("2.3", False)): ...


class TestDvrk23PackedContract(DriverContract, case=_case("2.3", True)): ...


class TestDvrk24PackedContract(DriverContract, case=_case("2.4", True)): ...
