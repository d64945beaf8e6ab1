"""``message_json``: the recorder's fast serialiser gives pydantic's bytes for every message."""

from __future__ import annotations

import random
import struct
import typing
from typing import Any

import numpy as np
import pytest
from pydantic import BaseModel

from schemas.messages import (
    FLAT_MESSAGE_TYPES,
    MESSAGE_TYPES,
    ForceEstimate,
    FrameInfo,
    Jacobian,
    JointState,
    Message,
    PoseSample,
    RecorderStatus,
    StreamStatus,
    TwistSample,
    WrenchSample,
    checked_message,
    message_json,
)

SPECIAL = [0.0, -0.0, 1e-7, 1e16, 1e21, 1e22, 5e-324, 1.7976931348623157e308, 0.1, 2.5e-5]
SPECIAL += [float("nan"), float("inf"), -float("inf")]


def _floats(rng: random.Random, n: int) -> list[float]:
    """Any doubles (every bit pattern, so subnormals, NaNs and huge exponents), some special."""
    out = [struct.unpack("<d", struct.pack("<Q", rng.getrandbits(64)))[0] for _ in range(n)]
    return [rng.choice(SPECIAL) if rng.random() < 0.2 else v for v in out]


def _examples(rng: random.Random) -> list[Message]:
    f = _floats(rng, 60)
    big = rng.getrandbits(63)
    return [
        WrenchSample(
            frame_id="sensor",
            device_time_s=f[0],
            force_n=f[1:4],
            torque_nm=f[4:7],
            rdt_sequence=big,
            ft_sequence=rng.getrandbits(32),
            status=-(2**31),
        ),
        WrenchSample(frame_id="body", device_time_s=None, force_n=[1, 2, 3], torque_nm=f[7:10]),
        JointState(
            device_time_s=f[10],
            name=["outer_yaw", 'ünïcode "quoted"\n'],
            position=f[11:13],
            velocity=[1, True],
            effort=[],  # ints and a bool validate to floats
        ),
        PoseSample(
            device_time_s=f[13],
            position_m=f[14:17],
            orientation_xyzw=f[17:21],
            reference_frame="PSM2_base",
            valid=False,
        ),
        TwistSample(device_time_s=None, linear_mps=f[21:24], angular_radps=f[24:27]),
        Jacobian(device_time_s=f[27], rows=6, cols=5, data=f[28:58]),
        FrameInfo(frame_index=big, device_time_s=f[58], width=960, height=540, encoding="png"),
        ForceEstimate(
            frame_index=3,
            frame_log_time_ns=-(2**62),
            frame_time_s=f[59],
            model="vs run",
            force_n=[0.5, 0, -1],
            latency_s=0.02,
            sensor_force_n=f[0:3] if big % 2 else None,
        ),
    ]


def test_flat_messages_serialise_as_pydantic_does() -> None:
    rng = random.Random(7)
    seen: set[type[Message]] = set()
    for _ in range(300):
        for message in _examples(rng):
            seen.add(type(message))
            assert message_json(message) == message.model_dump_json().encode(), message
    assert seen == FLAT_MESSAGE_TYPES


def test_every_message_model_without_a_nested_model_is_flat() -> None:
    """A field that holds a model (or a new model) must not take the ``__dict__`` path."""

    def nested(annotation: Any) -> bool:
        if isinstance(annotation, type) and issubclass(annotation, BaseModel):
            return True
        return any(nested(arg) for arg in typing.get_args(annotation))

    for model in MESSAGE_TYPES.values():
        has_model = any(nested(f.annotation) for f in model.model_fields.values())
        assert (model in FLAT_MESSAGE_TYPES) == (not has_model), model.__name__


@pytest.mark.parametrize(
    "value", [np.float64(1.25), np.float32(0.5), 2**70], ids=["f64", "f32", "bigint"]
)
def test_values_orjson_refuses_go_to_pydantic(value: Any) -> None:
    """Unvalidated fields (``model_construct``) with values ``orjson`` cannot write."""
    j = Jacobian.model_construct(device_time_s=1.0, rows=1, cols=1, data=[value], valid=True)
    assert message_json(j) == j.model_dump_json().encode()


def test_nested_models_are_written_by_pydantic() -> None:
    status = RecorderStatus(
        elapsed_s=1.5,
        file_size_bytes=10,
        streams=[
            StreamStatus(
                stream="psm", received=1, rejected=0, dropped=0, queue_depth=0, rate_hz=200.0
            )
        ],
        warnings=["late"],
    )
    assert message_json(status) == status.model_dump_json().encode()


def test_checked_messages_are_the_instances_validation_gives() -> None:
    import pickle

    rng = random.Random(3)
    for example in _examples(rng):
        fields = {name: getattr(example, name) for name in type(example).model_fields}
        message = type(example).model_validate(fields)  # every field given, as a driver does
        checked = checked_message(type(message), dict(fields))
        assert type(checked) is type(message)
        assert checked == message
        assert checked.model_fields_set == message.model_fields_set
        assert message_json(checked) == message.model_dump_json().encode()
        # (by JSON: NaN fields compare equal only as the same object)
        assert message_json(pickle.loads(pickle.dumps(checked))) == message_json(message)
        assert message_json(checked.model_copy(deep=True)) == message_json(message)
        assert repr(checked) == repr(message)
    # Still a model: attribute writes land in its fields, as on a validated one.
    js = checked_message(
        JointState,
        {
            "device_time_s": 1.0,
            "name": ["a"],
            "position": [0.5],
            "velocity": [],
            "effort": [],
            "valid": True,
        },
    )
    js.valid = False
    assert js.model_dump()["valid"] is False
