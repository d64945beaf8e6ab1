"""The dVRK streamer fake: the streamer's JSON shapes, pacing, and each injected fault as the
driver sees it."""

from __future__ import annotations

import itertools
import json
import socket
import time

import numpy as np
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
        "body/jacobian",
        "measured_cs",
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
    cp = bodies[4]["measured_cp"]
    assert len(cp["Position"]["Rotation"]) == 3 and len(cp["Position"]["Translation"]) == 3
    assert (cp["MovingFrame"], cp["ReferenceFrame"]) == ("PSM2", "PSM2_base")
    cv = bodies[5]["local/measured_cv"]
    assert len(cv["VelocityLinear"]) == 3 and len(cv["VelocityAngular"]) == 3
    # As the real streamer: no JSON serialiser for these two, always null.
    assert bodies[6] == {"body/measured_cf": None} and bodies[7] == {"body/jacobian": None}
    cs = bodies[8]["measured_cs"]
    assert set(cs) == {
        "Position",
        "PositionIsValid",
        "Velocity",
        "VelocityIsValid",
        "Force",
        "ForceIsValid",
        "Timestamp",
        "Valid",
    }
    assert cs["Position"] == cp["Position"]
    # Force is the body wrench estimate rotated into the base frame with Position's rotation.
    r = np.asarray(cs["Position"]["Rotation"])
    body = clip.psm.wrench_estimate[3]
    assert np.allclose(cs["Force"][:3], r @ body[:3], atol=1e-12)
    assert np.allclose(cs["Force"][3:], r @ body[3:], atol=1e-12)


def test_dvrk_23_sends_no_measured_cs_and_packed_is_one_object(clip: SimulatedClip) -> None:
    old = [json.loads(b) for b in streamer_datagrams(clip.psm, 3, 17.0, version="2.3")]
    assert "measured_cs" not in {next(iter(b)) for b in old}
    packed = streamer_datagrams(clip.psm, 3, 17.0, version="2.3", packed=True)
    assert len(packed) == 1
    merged = {k: v for b in old for k, v in b.items()}
    assert json.loads(packed[0]) == merged
    with pytest.raises(ValueError, match=r"2\.5"):
        streamer_datagrams(clip.psm, 3, 17.0, version="2.5")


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
    last: tuple[int, int, int] | None = None
    with fake, driver:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            samples.extend(s for s in driver.read(0.05) if isinstance(s, Sample))
        fake.stop()  # its thread has ended: everything it sent is in the socket's buffer
        quiet = 0
        while quiet < 3:  # drain until the socket has stayed empty for three reads
            got = driver.read(0.05)
            counts = driver.counters.snapshot()
            quiet = quiet + 1 if not got and counts == last else 0
            last = counts
            samples.extend(s for s in got if isinstance(s, Sample))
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
    assert rejected == injected - fake.null_duplicates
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
