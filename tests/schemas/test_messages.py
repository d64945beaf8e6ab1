from __future__ import annotations

import json

import pytest
from pydantic import ValidationError

from schemas.jsonschema import message_json_schema, message_schema_bytes
from schemas.messages import MESSAGE_TYPES, JointState, RecorderStatus, StreamStatus, WrenchSample


def test_wrench_round_trips_through_json() -> None:
    w = WrenchSample(
        frame_id="sensor",
        device_time_s=1.5,
        force_n=[0.1, -0.2, 3.0],
        torque_nm=[0.0, 0.01, 0.0],
        rdt_sequence=7,
        ft_sequence=1234,
        status=0,
    )
    assert WrenchSample.model_validate_json(w.model_dump_json()) == w


@pytest.mark.parametrize(
    "bad",
    [
        {"frame_id": "sensor", "device_time_s": 0.0, "force_n": [1, 2], "torque_nm": [0, 0, 0]},
        {
            "frame_id": "sensor",
            "device_time_s": 0.0,
            "force_n": [1, 2, 3],
            "torque_nm": [0, 0, 0],
            "unknown": 1,
        },
        {"frame_id": "sensor", "force_n": [1, 2, 3], "torque_nm": [0, 0, 0]},
    ],
)
def test_wrench_refuses_bad_input(bad: dict[str, object]) -> None:
    with pytest.raises(ValidationError):
        WrenchSample.model_validate(bad)


def test_recorder_status_counts_are_non_negative() -> None:
    with pytest.raises(ValidationError):
        StreamStatus(stream="force", received=-1, rejected=0, dropped=0, queue_depth=0, rate_hz=0)
    status = RecorderStatus(elapsed_s=1.0, file_size_bytes=10, streams=[])
    assert status.warnings == []


def test_every_message_has_a_json_schema_that_validates_its_fields() -> None:
    for name, model in MESSAGE_TYPES.items():
        schema = message_json_schema(model)
        assert schema["title"] == name
        assert "properties" in schema
        # Deterministic bytes: the channel schema must not change between runs.
        assert message_schema_bytes(name) == message_schema_bytes(name)
        assert json.loads(message_schema_bytes(name))["title"] == name


def test_joint_state_schema_lists_required_fields() -> None:
    schema = message_json_schema(JointState)
    assert set(schema["required"]) >= {"device_time_s", "name", "position"}  # type: ignore[call-overload]
