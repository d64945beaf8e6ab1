"""Bulk decoding validates against the model's own fields: the same values as the model, the
same refusals, a model's defaults for fields a message leaves out."""

from __future__ import annotations

from pathlib import Path

import pytest
from pydantic import BaseModel, ValidationError

from schemas.messages import MESSAGE_TYPES, JointState, WrenchSample
from sessions.decode import decode_columns, row_adapter
from sessions.errors import SessionFormatError
from sessions.reader import SessionReader
from sessions.records import ChunkMessage
from tests.dataset import fixtures_sessions as fx


def _msgs(*payloads: bytes) -> list[ChunkMessage]:
    return [ChunkMessage(1000 + i, 1, i, 0, p) for i, p in enumerate(payloads)]


def test_columns_equal_the_models_on_every_json_topic(tmp_path: Path) -> None:
    path = fx.write_session(tmp_path, seconds=0.5)
    with SessionReader(path) as r:
        for topic, summary in r.topics.items():
            model = MESSAGE_TYPES.get(summary.schema_name)
            if model is None or not summary.count:
                continue
            raw = [
                ChunkMessage(m.log_time_ns, 0, m.sequence, 0, m.data) for m in r.iter_raw([topic])
            ]
            columns = decode_columns(path, topic, model, raw)
            models = [model.model_validate_json(m.data) for m in raw]
            for name in model.model_fields:
                assert columns[name] == [getattr(m, name) for m in models], (topic, name)


WRENCH = b'{"frame_id":"sensor","device_time_s":1.5,"force_n":[1,2,3],"torque_nm":[0,0,0]}'


@pytest.mark.parametrize(
    "bad",
    [
        b'{"frame_id":"sensor","device_time_s":1.5,"force_n":[1,2],"torque_nm":[0,0,0]}',
        b'{"frame_id":"sensor","device_time_s":1.5,"force_n":[1,2,3],"torque_nm":[0,0,0],"x":1}',
        b'{"frame_id":"sensor","device_time_s":"soon","force_n":[1,2,3],"torque_nm":[0,0,0]}',
        b'{"frame_id":"sensor","force_n":[1,2,3],"torque_nm":[0,0,0]}',
        b'{"frame_id":"sensor","device_time_s":1.5,"force_n":[1,2,3],"torque_nm":[0,0,0],'
        b'"status":"ok"}',
        b"[1, 2, 3]",
        b"not json",
    ],
)
def test_rows_refuse_what_the_model_refuses(bad: bytes) -> None:
    with pytest.raises(ValidationError):
        WrenchSample.model_validate_json(bad)
    with pytest.raises(SessionFormatError, match=r"s\.mcap: topic /t, message at log time 1001 ns"):
        decode_columns(Path("s.mcap"), "/t", WrenchSample, _msgs(WRENCH, bad))


def test_left_out_fields_take_the_models_defaults() -> None:
    c = decode_columns(Path("s.mcap"), "/t", WrenchSample, _msgs(WRENCH))
    assert c["rdt_sequence"] == [None] and c["status"] == [None]
    js = b'{"device_time_s":null,"name":["a"],"position":[0.5]}'
    j = decode_columns(Path("s.mcap"), "/j", JointState, _msgs(js))
    assert j["velocity"] == [[]] and j["valid"] == [True] and j["device_time_s"] == [None]


def test_a_model_with_its_own_validator_is_validated_through_the_model() -> None:
    from pydantic import field_validator

    class Even(BaseModel):
        n: int

        @field_validator("n")
        @classmethod
        def _even(cls, v: int) -> int:
            if v % 2:
                raise ValueError("odd")
            return v

    adapter = row_adapter(Even)  # type: ignore[arg-type]
    assert adapter.validate_json(b'[{"n": 2}]') == [{"n": 2}]
    with pytest.raises(ValidationError):
        adapter.validate_json(b'[{"n": 3}]')
