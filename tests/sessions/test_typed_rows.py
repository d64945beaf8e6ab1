"""msgspec's rows against pydantic's: the same columns for what both accept, pydantic's answer
(values or refusal) for everything msgspec refuses, on written and broken messages of every
model that has a struct."""

from __future__ import annotations

import json
import random
import types
from pathlib import Path
from typing import Any, Union, get_args, get_origin

import pytest

from schemas.messages import MESSAGE_TYPES, FrameInfo, Jacobian, JointState, WrenchSample
from sessions.decode import Columns, decode_columns, decode_message, row_adapter
from sessions.errors import SessionFormatError
from sessions.records import ChunkMessage
from sessions.typed_rows import row_struct

TYPED = [m for m in MESSAGE_TYPES.values() if row_struct(m) is not None]


def test_every_stream_curation_reads_has_a_struct() -> None:
    names = {m.__name__ for m in TYPED}
    assert {"WrenchSample", "JointState", "PoseSample", "TwistSample", "Jacobian"} <= names
    assert "FrameInfo" in names
    assert "RecorderStatus" not in names  # nested models stay with pydantic


def _value(rng: random.Random, annotation: Any, metadata: list[Any]) -> Any:
    lengths = {type(m).__name__: getattr(m, "min_length", None) for m in metadata}
    origin, args = get_origin(annotation), get_args(annotation)
    if origin in (Union, types.UnionType):
        inner = next(a for a in args if a is not type(None))
        return None if rng.random() < 0.2 else _value(rng, inner, metadata)
    if origin is list:
        n = lengths.get("MinLen") or rng.randrange(0, 8)
        return [_value(rng, args[0], []) for _ in range(n)]
    if annotation is float:
        return rng.choice([rng.uniform(-1e3, 1e3), rng.randrange(-5, 5), 0.0, -0.0, 1e-310, 1e308])
    if annotation is int:
        low = 1 if any(type(m).__name__ == "Gt" for m in metadata) else 0
        return rng.choice([low, rng.randrange(low, 10**6), 2**62])
    if annotation is bool:
        return rng.random() < 0.5
    return rng.choice(["", "sensor", "körper", "\u8eab", 'quote " and \\ back'])


def _message(rng: random.Random, model: Any) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for name, info in model.model_fields.items():
        if info.is_required() or rng.random() < 0.6:
            out[name] = _value(rng, info.annotation, info.metadata)
    return out


_ODD_VALUES = [
    '"1.5"', "1.0", "0", "1", "true", "null", "NaN", "Infinity", "-Infinity", "1e400",
    str(2**70), "[]", "[1, 2]", '["a", 1]', "{}", '"\\ud800"', '"x"', "-0", "1E2",
]  # fmt: skip


def _broken(rng: random.Random, model: Any, msg: dict[str, Any]) -> bytes:
    text = json.dumps(msg).encode()
    kind = rng.randrange(9)
    names = list(model.model_fields)
    if kind == 0:  # one field's value replaced by an odd one
        name = rng.choice(names)
        rest = {k: v for k, v in msg.items() if k != name}
        body = json.dumps(rest)[1:-1]
        odd = rng.choice(_ODD_VALUES)
        return ("{" + (body + ", " if body else "") + f'"{name}": {odd}' + "}").encode()
    if kind == 1:  # an unknown field
        return text[:-1] + (b', "extra": 1}' if msg else b'"extra": 1}')
    if kind == 2:  # a field left out
        name = rng.choice(names)
        return json.dumps({k: v for k, v in msg.items() if k != name}).encode()
    if kind == 3:  # a key twice
        name = rng.choice(names)
        odd = rng.choice(_ODD_VALUES)
        return text[:-1] + (b", " if msg else b"") + f'"{name}": {odd}'.encode() + b"}"
    if kind == 4:  # two values in one payload
        return text + b", " + text
    if kind == 5:  # cut
        return text[: rng.randrange(len(text))]
    if kind == 6:  # bytes that are not UTF-8 inside a string
        return text.replace(b'"', b'"\xff', 1)
    if kind == 7:  # not an object
        return rng.choice([b"[1, 2, 3]", b"1", b'"x"', b"null", b""])
    return text + rng.choice([b" x", b"}", b" "])  # trailing text (or a harmless space)


def _pydantic_only(model: Any, msgs: list[ChunkMessage]) -> Columns:
    """What ``decode_columns`` answered before msgspec: pydantic's rows, or its refusal."""
    joined = b"[" + b",".join(m.data for m in msgs) + b"]"
    try:
        rows = row_adapter(model).validate_json(joined)
    except Exception:
        rows = None
    if rows is None or len(rows) != len(msgs):
        for m in msgs:
            decode_message(Path("s.mcap"), "/t", model, m)
        raise SessionFormatError("s.mcap: topic /t: messages do not decode")
    return Columns(model, rows)


def _answer(decode: Any, model: Any, msgs: list[ChunkMessage]) -> Any:
    try:
        cols = decode(model, msgs)
    except SessionFormatError as exc:
        return ("refused", str(exc))
    return {name: cols[name] for name in model.model_fields}


@pytest.mark.parametrize("model", TYPED, ids=lambda m: m.__name__)
def test_msgspec_rows_answer_as_pydantic_on_written_and_broken_messages(model: Any) -> None:
    rng = random.Random(model.__name__)
    typed = refused = 0
    for _ in range(400):
        n = rng.randrange(1, 5)
        payloads = [json.dumps(_message(rng, model)).encode() for _ in range(n)]
        if rng.random() < 0.7:
            i = rng.randrange(n)
            payloads[i] = _broken(rng, model, json.loads(payloads[i]))
        msgs = [ChunkMessage(1000 + i, 1, i, 0, p) for i, p in enumerate(payloads)]
        new = _answer(lambda m, ms: decode_columns(Path("s.mcap"), "/t", m, ms), model, msgs)
        old = _answer(_pydantic_only, model, msgs)
        assert repr(new) == repr(old), payloads  # repr: NaN equals NaN, -0.0 is not 0.0
        if isinstance(new, tuple):
            refused += 1
        elif decode_columns(Path("s.mcap"), "/t", model, msgs).typed:
            typed += 1
    assert typed > 100 and refused > 50  # both ways were taken


def test_written_messages_take_the_msgspec_rows() -> None:
    rng = random.Random(3)
    for model in (WrenchSample, JointState, Jacobian, FrameInfo):
        msgs = [
            ChunkMessage(i, 1, i, 0, json.dumps(_message(rng, model)).encode()) for i in range(20)
        ]
        assert decode_columns(Path("s.mcap"), "/t", model, msgs).typed


def test_a_payload_of_two_messages_is_refused_not_read_as_two_rows() -> None:
    one = b'{"frame_id":"sensor","device_time_s":1.5,"force_n":[1,2,3],"torque_nm":[0,0,0]}'
    msgs = [ChunkMessage(1000, 1, 0, 0, one + b"," + one), ChunkMessage(1001, 1, 1, 0, one)]
    with pytest.raises(SessionFormatError, match="message at log time 1000 ns"):
        decode_columns(Path("s.mcap"), "/t", WrenchSample, msgs)
