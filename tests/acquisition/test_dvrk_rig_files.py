"""The shipped dVRK side (acquisition/rigs/dvrk/): the streamer configurations name exactly the
commands the fake sends for that dVRK version, the manager file runs the streamer at 200 Hz,
and the recording PC's rig configuration loads."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from acquisition.fakes.dvrk import streamer_commands
from acquisition.sim import SimulatedClip, simulate_clip
from schemas.conditions import ClipName
from schemas.rig import load_rig_config

DVRK = Path(__file__).resolve().parents[2] / "acquisition" / "rigs" / "dvrk"
TYPES = {"prmStateJoint", "prmPositionCartesianGet", "prmVelocityCartesianGet"}


@pytest.fixture(scope="module")
def clip() -> SimulatedClip:
    return simulate_clip(
        ClipName.parse("C_M1_T1_01"), seed=0, clip_seconds=1.0, image_size=(32, 18)
    )


@pytest.mark.parametrize(
    ("name", "version"), [("streamer-PSM2.json", "2.4"), ("streamer-PSM2-dvrk23.json", "2.3")]
)
def test_streamer_configuration_matches_what_the_fake_sends(
    clip: SimulatedClip, name: str, version: str
) -> None:
    config = json.loads((DVRK / name).read_text())
    assert isinstance(config["port"], str) and config["port"] == "48051"
    commands = [c["name"] for c in config["read-commands"]]
    assert commands == list(streamer_commands(clip.psm, 0, 1.0, version=version))
    types = {c["name"]: c["type"] for c in config["read-commands"]}
    assert ("measured_cs" in types) == (version == "2.4")
    if version == "2.4":
        assert types["measured_cs"] == "prmStateCartesian"
    assert {types[c] for c in ("measured_js", "measured_cp", "local/measured_cv")} <= TYPES


def test_manager_file_runs_the_streamer_at_200_hz() -> None:
    manager = json.loads((DVRK / "manager-streamer-PSM2.json").read_text())
    (component,) = manager["components"]
    assert component["constructor-arg"]["Period"] == 0.005
    assert (DVRK / component["configure-parameter"]).is_file()
    (connection,) = manager["connections"]
    assert connection["required"]["component"] == component["constructor-arg"]["Name"]


def test_recording_pc_rig_configuration_loads() -> None:
    rig = load_rig_config(DVRK / "rig.toml")
    assert rig.psm.port == 48051 and rig.psm.rate_hz == 200 and rig.psm.tool is None
