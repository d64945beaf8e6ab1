"""The Net CANbus driver against the fake board on python-can's ``virtual`` bus."""

from __future__ import annotations

import time
import uuid
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
import pytest

from acquisition.clock import HostClock
from acquisition.drivers.base import Sample
from acquisition.drivers.netcan import STATUS_ERROR_BIT, NetCANDriver
from acquisition.fakes.faults import FaultPlan, FaultWindow
from acquisition.fakes.netcan import FakeNetCAN
from acquisition.fakes.wrench_sources import constant_source, sine_source
from schemas.messages import WrenchSample
from schemas.rig import NetCANSettings
from schemas.topics import FORCE
from tests.acquisition.drivers.contract import DriverCase, DriverContract


def channel() -> str:
    return f"netcan-test-{uuid.uuid4().hex}"


@contextmanager
def netcan_device() -> Iterator[NetCANSettings]:
    with FakeNetCAN(sine_source(), channel=channel(), base_id=3) as fake:
        # A generous answer timeout: on a loaded machine a late answer is not a lost poll.
        yield fake.settings(rate_hz=500.0, timeout_s=0.5)


def absent_board() -> tuple[NetCANSettings, str]:
    name = channel()
    settings = NetCANSettings(driver="netcan", interface="virtual", channel=name, base_id=5)
    return settings, f"can://virtual/{name}"


NETCAN_CASE = DriverCase("netcan", netcan_device, absent_board, rate_hz=500.0)


class TestNetCANContract(DriverContract, case=NETCAN_CASE): ...


def read_for(driver: NetCANDriver, seconds: float) -> list[Sample]:
    out: list[Sample] = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        out.extend(s for s in driver.read(0.05) if isinstance(s, Sample))
    return out


def wrench(sample: Sample) -> WrenchSample:
    assert isinstance(sample.message, WrenchSample)
    return sample.message


def test_reads_the_board_identity_and_calibration() -> None:
    fake = FakeNetCAN(sine_source(), channel=channel(), serial="FT98765", firmware=(3, 2, 1))
    with fake, NetCANDriver(fake.settings(), HostClock()) as driver:
        info = driver.device_info()
        attachment = driver.attachments()["netcan_calibration.txt"].decode()
        np.testing.assert_array_equal(driver.matrix, fake.matrix)
        counts = driver.counts
    assert counts is not None
    assert (counts.counts_per_force, counts.counts_per_torque) == (1_000_000, 1_000_000)
    assert (info.serial, info.firmware) == ("FT98765", "3.2.1")
    assert "counts_per_force 1000000" in attachment and "force_unit N" in attachment


def test_computes_force_and_torque_from_the_gauges() -> None:
    force, torque = (1.2, -3.4, 5.6), (0.05, -0.02, 0.1)
    cpf, cpt = 800_000, 2_000_000
    source = constant_source(force, torque)
    fake = FakeNetCAN(source, channel=channel(), counts_per_force=cpf, counts_per_torque=cpt)
    with fake, NetCANDriver(fake.settings(rate_hz=200.0, timeout_s=0.5), HostClock()) as driver:
        samples = read_for(driver, 0.1)
        matrix = driver.matrix
    # Gauges are whole numbers: each output may be off by half a count through its row.
    per_unit = np.array([cpf] * 3 + [cpt] * 3, dtype=float)
    tolerance = 0.5 * np.abs(matrix).sum(axis=1) / per_unit
    m = wrench(samples[-1])
    got = np.array(m.force_n + m.torque_nm)
    assert np.all(np.abs(got - np.array(force + torque)) <= tolerance + 1e-12)
    assert samples[-1].topic == FORCE and m.frame_id == "sensor" and m.status == 0
    assert [s.sequence for s in samples] == list(range(1, len(samples) + 1))


def test_listens_only_to_its_own_board() -> None:
    bus = channel()
    with (
        FakeNetCAN(constant_source((1.0, 0.0, 0.0)), channel=bus, base_id=1),
        FakeNetCAN(constant_source((0.0, 2.0, 0.0)), channel=bus, base_id=2) as fake,
        NetCANDriver(fake.settings(rate_hz=200.0, timeout_s=0.5), HostClock()) as driver,
    ):
        samples = read_for(driver, 0.1)
        _, rejected, dropped = driver.counters.snapshot()
    assert wrench(samples[-1]).force_n == pytest.approx([0.0, 2.0, 0.0], abs=2e-3)
    assert (rejected, dropped) == (0, 0)


def test_keeps_and_counts_samples_with_the_error_bit() -> None:
    plan = FaultPlan(error_windows=(FaultWindow(start_s=0.05, duration_s=0.1),))
    fake = FakeNetCAN(sine_source(), channel=channel(), faults=plan)
    with fake, NetCANDriver(fake.settings(rate_hz=200.0), HostClock()) as driver:
        samples = read_for(driver, 0.3)
        errors = driver.error_records
    flagged = [s for s in samples if (wrench(s).status or 0) & STATUS_ERROR_BIT]
    assert len(flagged) == errors == fake.faults.counts.error_flagged >= 5
    assert len(flagged) < len(samples)


def test_a_silent_board_counts_dropped_polls_and_comes_back() -> None:
    plan = FaultPlan(silences=(FaultWindow(start_s=0.1, duration_s=0.15),))
    with FakeNetCAN(sine_source(), channel=channel(), faults=plan) as fake:
        settings = fake.settings(rate_hz=200.0, timeout_s=0.02)
        with NetCANDriver(settings, HostClock()) as driver:
            samples = read_for(driver, 0.45)
            received, _, dropped = driver.counters.snapshot()
            last_ns = driver.counters.last_receive_ns
            now_ns = driver.clock.now_ns()
    assert dropped >= 3
    assert received == len(samples) and last_ns is not None
    assert now_ns - last_ns < 200_000_000  # data came back after the silence


@pytest.mark.parametrize(
    ("plan", "rejected_per_fault", "dropped_per_fault", "kind"),
    [
        (FaultPlan(garbage_rate_hz=60.0, seed=1), 1, 0, "garbage"),
        (FaultPlan(wrong_header_rate_hz=60.0, seed=2), 1, 0, "wrong_header"),
        (FaultPlan(duplicate_probability=0.1, seed=3), 1, 0, "duplicated"),
        # A cut first frame is refused, and its poll then waits out the timeout: dropped.
        (FaultPlan(truncate_probability=0.1, seed=4), 1, 1, "truncated"),
    ],
    ids=["garbage", "wrong-header", "duplicates", "truncated"],
)
def test_bad_frames_are_counted_and_polling_goes_on(
    plan: FaultPlan, rejected_per_fault: int, dropped_per_fault: int, kind: str
) -> None:
    with FakeNetCAN(sine_source(), channel=channel(), faults=plan) as fake:
        # Long enough that only a cut answer times out, even on a loaded machine.
        timeout_s = 0.1 if kind == "truncated" else 0.5
        settings = fake.settings(rate_hz=200.0, timeout_s=timeout_s)
        with NetCANDriver(settings, HostClock()) as driver:
            samples = read_for(driver, 0.35)
            received, rejected, dropped = driver.counters.snapshot()
    injected = getattr(fake.faults.counts, kind)
    assert injected >= 3
    assert rejected == rejected_per_fault * injected
    assert dropped == dropped_per_fault * injected
    assert received == len(samples) >= 15
