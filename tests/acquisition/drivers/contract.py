"""The contract every ``Driver`` keeps, run against each implementation (against its fake here;
against the device where a lab sets one up).

To add a driver, describe it with a ``DriverCase`` and subclass ``DriverContract`` in its own
test module, one line::

    class TestDvrkContract(DriverContract, case=DVRK_CASE): ...

A ``DriverCase`` says how to start a healthy device (a context manager yielding the rig
settings that reach it), how to name one that is not there, and the rate each stream runs at.
Streams are told apart by ``Sample.topic`` (``Frame`` items count as the stream ``"frames"``).
"""

from __future__ import annotations

import time
from collections import defaultdict
from collections.abc import Callable
from contextlib import AbstractContextManager
from dataclasses import dataclass
from typing import Any, ClassVar

import pytest

from acquisition.clock import HostClock
from acquisition.drivers.base import DRIVERS, Driver, Frame, Sample, driver_class
from acquisition.errors import AcquisitionError, DeviceConnectionError
from schemas.messages import Message, message_json


@dataclass(frozen=True)
class DriverCase:
    """How to run the contract against one driver."""

    id: str
    device: Callable[[], AbstractContextManager[Any]]
    """Start a healthy device (fake); the context yields the settings that reach it."""
    absent: Callable[[], tuple[Any, str]]
    """Settings of a device that is not there, and the text the refusal must name."""
    rate_hz: float
    """Nominal rate of every stream the driver delivers."""
    measure_s: float = 0.5
    read_timeout_s: float = 0.1


def _stream(item: Sample | Frame) -> str:
    return item.topic if isinstance(item, Sample) else "frames"


def _read_window(driver: Driver, seconds: float, timeout_s: float) -> list[Sample | Frame]:
    out: list[Sample | Frame] = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        out.extend(driver.read(timeout_s))
    return out


def _rates(items: list[Sample | Frame]) -> dict[str, float]:
    """Receive rate per stream, Hz, from the host stamps of one window."""
    stamps: dict[str, list[int]] = defaultdict(list)
    for item in items:
        stamps[_stream(item)].append(item.host_time_ns)
    return {
        stream: (len(t) - 1) / ((t[-1] - t[0]) / 1e9) if len(t) > 1 and t[-1] > t[0] else 0.0
        for stream, t in stamps.items()
    }


def _assert_as_validated(message: Message) -> None:
    """A driver's message is what pydantic's validation makes of its fields (drivers may build
    checked messages without it: ``schemas.messages.checked_message``): equal, same fields
    set, same JSON, plain types."""
    validated = type(message).model_validate(dict(message.__dict__))
    assert message == validated
    assert message.model_fields_set == validated.model_fields_set
    assert message_json(message) == validated.model_dump_json().encode()
    assert message.model_dump() == validated.model_dump()


def _all_close(rates: dict[str, float], nominal_hz: float) -> bool:
    return bool(rates) and all(abs(r - nominal_hz) <= 0.10 * nominal_hz for r in rates.values())


class DriverContract:
    """The suite; a subclass names its case with ``class T(DriverContract, case=...)``."""

    case: ClassVar[DriverCase]

    def __init_subclass__(cls, case: DriverCase | None = None) -> None:
        super().__init_subclass__()
        if case is not None:
            cls.case = case

    def make(self, settings: Any) -> Driver:
        return driver_class(settings.driver)(settings, HostClock())

    def test_registered_by_name(self) -> None:
        with self.case.device() as settings:
            cls = driver_class(settings.driver)
        assert DRIVERS[cls.name] is cls
        assert cls.device in {"force_sensor", "psm", "camera"}

    def test_open_and_close_are_idempotent(self) -> None:
        with self.case.device() as settings:
            driver = self.make(settings)
            assert not driver.is_open
            driver.open()
            driver.open()
            assert driver.is_open
            driver.close()
            driver.close()
            assert not driver.is_open
            with pytest.raises(AcquisitionError):
                driver.read(0.01)
            with pytest.raises(AcquisitionError):
                driver.open()

    def test_context_manager_closes_on_error(self) -> None:
        with self.case.device() as settings:
            driver = self.make(settings)
            with pytest.raises(RuntimeError, match="boom"), driver:
                assert driver.is_open
                raise RuntimeError("boom")
            assert not driver.is_open

    def test_refuses_an_absent_device_naming_it(self) -> None:
        settings, where = self.case.absent()
        driver = self.make(settings)
        with pytest.raises(DeviceConnectionError) as info:
            driver.open()
        assert where in str(info.value)
        assert driver.device in str(info.value)
        assert not driver.is_open
        driver.close()

    def test_streams_at_the_configured_rate_with_clean_counters(self) -> None:
        items: list[Sample | Frame] = []
        rates: list[dict[str, float]] = []
        with self.case.device() as settings:
            driver = self.make(settings)
            # Before opening: a driver may stamp input with its kernel arrival time, which can
            # precede the first read (never the open).
            before_ns = driver.clock.now_ns()
            with driver:
                warm_up_end = time.monotonic() + 0.1
                while time.monotonic() < warm_up_end:
                    items.extend(driver.read(self.case.read_timeout_s))
                # A window of measure_s; on a loaded machine a stall can spoil one, so up to
                # three.
                for _ in range(3):
                    window = _read_window(driver, self.case.measure_s, self.case.read_timeout_s)
                    items.extend(window)
                    rates.append(_rates(window))
                    if _all_close(rates[-1], self.case.rate_hz):
                        break
                after_ns = driver.clock.now_ns()
                received, rejected, dropped = driver.counters.snapshot()
                last_ns = driver.counters.last_receive_ns
                info = driver.device_info()
        assert items, "no data from a healthy device"
        assert received == len(items)
        assert (rejected, dropped) == (0, 0)
        assert last_ns is not None and before_ns <= last_ns <= after_ns
        assert info.driver == driver.name and info.address == driver.address()
        stamps: dict[str, list[int]] = defaultdict(list)
        for item in items:
            stamps[_stream(item)].append(item.host_time_ns)
        for stream, times in stamps.items():
            assert times == sorted(times), f"{stream}: host times go back"
            assert before_ns <= times[0] and times[-1] <= after_ns
        assert _all_close(rates[-1], self.case.rate_hz), (
            f"rates {rates}, nominal {self.case.rate_hz}"
        )
        for item in items:
            if isinstance(item, Sample):
                _assert_as_validated(item.message)

    def test_read_with_zero_timeout_returns_a_list(self) -> None:
        with self.case.device() as settings, self.make(settings) as driver:
            assert isinstance(driver.read(0.0), list)
