"""The dVRK streamer fake: the streamer's JSON shapes, pacing, and each injected fault as the
driver sees it."""

from __future__ import annotations

import itertools
import json
import socket
import time

import pytest

from acquisition.clock import HostClock
from acquisition.drivers.base import Sample
from acquisition.drivers.dvrk import DvrkDriver
from acquisition.fakes.dvrk import DvrkFake, streamer_datagrams
from acquisition.fakes.faults import FaultPlan, FaultWindow
from acquisition.fakes.rig import free_udp_port
from acquisition.sim import SimulatedClip, simulate_clip
from schemas import topics
from schemas.conditions import ClipName
from schemas.messages import JointState
from schemas.rig import DvrkSettings


@pytest.fixture(scope="module")
def clip() -> SimulatedClip:
    return simulate_clip(
        ClipName.parse("C_M1_T1_02"), seed=5, clip_seconds=2.0, image_size=(32, 18)
    )


def test_datagram_shapes(clip: SimulatedClip) -> None:
    bodies = [json.loads(b) for b in streamer_datagrams(clip.psm, 3, 17.0)]
    commands = [next(iter(b)) for b in bodies]
    assert commands == [
        "measured_js",
        "setpoint_js",
        "jaw/measured_js",
        "jaw/setpoint_js",
        "measured_cp",
        "local/measured_cv",
        "body/measured_cf",
        "measured_cs",
        "body/jacobian",
    ]
    js = bodies[0]["measured_js"]
    assert set(js) == {
        "Name",
        "Position",
        "Velocity",
        "Effort",
        "Timestamp",
        "AutomaticTimestamp",
        "Valid",
    }
    assert len(js["Position"]) == 6 and js["Timestamp"] == 17.0
    cp = bodies[4]["measured_cp"]["Position"]
    assert len(cp["Rotation"]) == 3 and len(cp["Translation"]) == 3
    cv = bodies[5]["local/measured_cv"]
    assert len(cv["VelocityLinear"]) == 3 and len(cv["VelocityAngular"]) == 3
    assert len(bodies[6]["body/measured_cf"]["Force"]) == 6
    assert len(bodies[8]["body/jacobian"]) == 6
    nulls = [json.loads(b) for b in streamer_datagrams(clip.psm, 3, 17.0, measured_cf_null=True)]
    assert nulls[6] == {"body/measured_cf": None}


def test_sends_newline_terminated_datagrams_at_the_clip_rate(clip: SimulatedClip) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        sock.settimeout(1.0)
        port = sock.getsockname()[1]
        t0 = time.monotonic()
        with DvrkFake(clip, port=port) as fake:
            first = sock.recv(65536)
            time.sleep(0.5)
        elapsed = time.monotonic() - t0
        assert first.endswith(b"\n") and b"measured_js" in first
        # paced by the clip's 200 Hz: never ahead of real time
        assert 1 <= fake.periods_sent <= 200 * elapsed + 2


def run_with_faults(
    clip: SimulatedClip, plan: FaultPlan, seconds: float
) -> tuple[DvrkDriver, DvrkFake, list[Sample]]:
    port = free_udp_port()
    driver = DvrkDriver(DvrkSettings(driver="dvrk", bind_host="127.0.0.1", port=port), HostClock())
    samples: list[Sample] = []
    # The fake starts sending once the driver listens, so nothing injected is lost unheard.
    fake = DvrkFake(clip, port=port, faults=plan, start_monotonic_s=time.monotonic() + 0.3)
    with fake, driver:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            samples.extend(s for s in driver.read(0.05) if isinstance(s, Sample))
        fake.stop()
        samples.extend(s for s in driver.read(0.05) if isinstance(s, Sample))
    return driver, fake, samples


@pytest.mark.parametrize(
    ("plan", "count"),
    [
        (FaultPlan(garbage_rate_hz=50.0, seed=1), "garbage"),
        (FaultPlan(wrong_header_rate_hz=50.0, seed=2), "wrong_header"),
        (FaultPlan(truncate_probability=0.05, seed=3), "truncated"),
        (FaultPlan(duplicate_probability=0.05, seed=4), "duplicated"),
    ],
)
def test_bad_datagrams_are_rejected_one_for_one(
    clip: SimulatedClip, plan: FaultPlan, count: str
) -> None:
    driver, fake, samples = run_with_faults(clip, plan, 0.8)
    injected = getattr(fake.injector.counts, count)
    assert injected > 0
    received, rejected, _ = driver.counters.snapshot()
    # A bare Jacobian has no device time: its repeat is kept (equal values are no proof).
    jacobians = [s.message for s in samples if s.topic == topics.PSM_JACOBIAN]
    kept_repeats = sum(a == b for a, b in itertools.pairwise(jacobians))
    assert rejected + kept_repeats == injected
    assert kept_repeats == 0 or count == "duplicated"
    assert received == len(samples)
    stamps = [s.message.device_time_s for s in samples if s.topic == topics.PSM_MEASURED_JS]
    assert stamps == sorted(set(stamps))  # no duplicate reached the output


def test_silence_then_resume_counts_dropped(clip: SimulatedClip) -> None:
    plan = FaultPlan(silences=(FaultWindow(start_s=0.4, duration_s=0.3),))
    driver, fake, samples = run_with_faults(clip, plan, 1.2)
    js = [s for s in samples if s.topic == topics.PSM_MEASURED_JS]
    stamps = [s.message.device_time_s for s in js if isinstance(s.message, JointState)]
    gaps = [b - a for a, b in itertools.pairwise(stamps) if a is not None and b is not None]
    assert max(gaps) >= 0.25  # the silence, in the device's clock
    assert fake.injector.counts.silenced > 0
    _, _, dropped = driver.counters.snapshot()
    assert dropped >= 7 * 50  # about 60 periods × 7 timestamped commands (Jacobian has none)


def test_error_window_sends_valid_false(clip: SimulatedClip) -> None:
    plan = FaultPlan(error_windows=(FaultWindow(start_s=0.0, duration_s=10.0),))
    _, fake, samples = run_with_faults(clip, plan, 0.3)
    js = [s.message for s in samples if s.topic == topics.PSM_MEASURED_JS]
    assert js and all(isinstance(m, JointState) and not m.valid for m in js)
    assert fake.injector.counts.error_flagged > 0
