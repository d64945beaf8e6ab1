"""Recording a dVRK through the driver, for every form a real streamer sends (dVRK 2.3, 2.4,
packed before 2022): the body Jacobian is computed from measured_js and matches the simulated
arm's; the wrench (2.4 only) is rotated into the body frame and matches the simulated estimate;
the session metadata says how each was obtained."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from acquisition.clock import HostClock
from acquisition.drivers.dvrk import DvrkDriver
from acquisition.fakes.dvrk import DvrkFake
from acquisition.fakes.rig import free_udp_port, simulated_rig_config
from acquisition.recorder import record_session
from acquisition.sim import SimulatedClip, simulate_clip
from schemas import topics
from schemas.conditions import ClipName
from schemas.rig import DvrkSettings

CLIP = ClipName.parse("C_M1_T1_05")
SECONDS = 10.0


@pytest.fixture(scope="module")
def clip() -> SimulatedClip:
    return simulate_clip(CLIP, seed=4, clip_seconds=3.0, image_size=(32, 18))


def _messages(path: Path) -> tuple[dict[str, list[dict[str, object]]], dict[str, object]]:
    by_topic: dict[str, list[dict[str, object]]] = {}
    with path.open("rb") as f:
        reader = make_reader(f)
        for _, channel, message in reader.iter_messages():
            by_topic.setdefault(channel.topic, []).append(json.loads(message.data))
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    return by_topic, json.loads(meta["session"]["json"])


@pytest.mark.parametrize(
    ("version", "packed"),
    [("2.3", False), ("2.4", False), ("2.3", True), ("2.4", True)],
    ids=["dvrk-2.3", "dvrk-2.4", "packed", "packed-2.4"],
)
def test_records_ten_seconds_with_computed_jacobian_and_body_wrench(
    clip: SimulatedClip, tmp_path: Path, version: str, packed: bool
) -> None:
    port = free_udp_port()
    settings = DvrkSettings(driver="dvrk", bind_host="127.0.0.1", port=port, tool="T1")
    rig = simulated_rig_config().model_copy(update={"psm": settings})
    fake = DvrkFake(
        clip, port=port, version=version, packed=packed, start_monotonic_s=time.monotonic() + 0.3
    )
    with fake:
        result = record_session(
            rig,
            clip=CLIP,
            out_dir=tmp_path,
            duration_s=SECONDS,
            drivers={"psm": DvrkDriver(settings, HostClock())},
            handle_signals=False,
        )
    by_topic, session = _messages(result.path)
    (psm,) = result.streams
    assert (psm.rejected, psm.dropped) == (0, 0)

    index = {tuple(q): i for i, q in enumerate(clip.psm.measured_position.tolist())}
    states = {m["device_time_s"]: m["position"] for m in by_topic[topics.PSM_MEASURED_JS]}
    assert len(states) >= 0.9 * SECONDS * 200  # nominal rate, nothing lost (dropped == 0)
    sample_of = {t: index[tuple(q)] for t, q in states.items()}  # type: ignore[arg-type]

    jacobians = by_topic[topics.PSM_JACOBIAN]
    assert sorted(m["device_time_s"] for m in jacobians) == sorted(states)  # type: ignore[type-var]
    worst = max(
        float(
            np.max(
                np.abs(
                    np.reshape(m["data"], (6, 6)) - clip.psm.jacobian[sample_of[m["device_time_s"]]]  # type: ignore[index]
                )
            )
        )
        for m in jacobians
    )
    assert worst < 1e-9
    devices = session["devices"]
    assert isinstance(devices, dict)
    streams = devices["psm"]["streams"]
    assert "computed from /PSM/measured_js" in streams[topics.PSM_JACOBIAN]

    if version == "2.3":
        assert topics.PSM_MEASURED_CF not in by_topic
        assert streams[topics.PSM_MEASURED_CF].startswith("absent")
        return
    wrenches = by_topic[topics.PSM_MEASURED_CF]
    wrench_times = {m["device_time_s"] for m in wrenches}
    assert len(wrench_times) == len(wrenches)
    # One per period. Each period's measured_cs follows its measured_js, so the session's
    # start may fall between the two (its first wrench without a state) and its end likewise
    # (its last state without a wrench); nothing else may lack its pair.
    unpaired = sorted(wrench_times - set(states))  # type: ignore[type-var]
    assert set(unpaired) <= {min(wrench_times)}, (  # type: ignore[type-var]
        f"{len(unpaired)} wrenches without a state: {unpaired[:6]}; first {sorted(states)[:3]}"  # type: ignore[type-var]
    )
    missing = sorted(set(states) - wrench_times)  # type: ignore[type-var]
    last = sorted(states)[-3:]  # type: ignore[type-var]
    assert set(missing) <= {max(states)}, (  # type: ignore[type-var]
        f"{len(missing)} periods without a wrench: {missing[:6]}; last periods {last}"
    )
    worst = 0.0
    for m in wrenches:
        assert m["frame_id"] == "body"
        if m["device_time_s"] not in sample_of:
            continue  # the start's unpaired wrench: no state to find its sample by
        expected = clip.psm.wrench_estimate[sample_of[m["device_time_s"]]]  # type: ignore[index]
        got = np.concatenate([m["force_n"], m["torque_nm"]])  # type: ignore[list-item]
        worst = max(worst, float(np.max(np.abs(got - expected))))
    assert worst < 1e-9
    assert "measured_cs" in streams[topics.PSM_MEASURED_CF]
