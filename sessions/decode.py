"""Decoding message payloads: JSON through the pydantic models of ``schemas/messages.py`` (the
models are contract 1's schemas), camera images through Foxglove's protobuf.

This is the one place a session file's JSON becomes Python objects: the reader's arrays,
``iter_decoded`` and inspection all decode here, so a message that breaks its schema is refused
the same way everywhere, with the file, topic and log time in the error.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import cache
from pathlib import Path
from typing import Any

from pydantic import TypeAdapter, ValidationError

from schemas.messages import Message
from sessions.errors import SessionFormatError
from sessions.records import ChunkMessage


def first_errors(exc: ValidationError, limit: int = 3) -> str:
    """The first ``limit`` validation errors as ``field: message`` joined by ``; ``."""
    parts = [
        f"{'.'.join(str(p) for p in e['loc']) or '(top level)'}: {e['msg']}"
        for e in exc.errors()[:limit]
    ]
    return "; ".join(parts)


@cache
def _list_adapter(model: type[Message]) -> TypeAdapter[list[Any]]:
    return TypeAdapter(list[model])  # type: ignore[valid-type]


def decode_message(path: Path, topic: str, model: type[Message], msg: ChunkMessage) -> Message:
    """One JSON message validated into ``model``; ``SessionFormatError`` names where it fails."""
    try:
        return model.model_validate_json(msg.data)
    except ValidationError as exc:
        raise SessionFormatError(
            f"{path}: topic {topic}, message at log time {msg.log_time_ns} ns: {first_errors(exc)}"
        ) from exc


def decode_messages(
    path: Path, topic: str, model: type[Message], msgs: Sequence[ChunkMessage]
) -> list[Any]:
    """Every message of ``msgs`` validated into ``model``, in one pass over their JSON.

    On failure the messages are validated one by one to name the first bad one.
    """
    if not msgs:
        return []
    try:
        return _list_adapter(model).validate_json(b"[" + b",".join(m.data for m in msgs) + b"]")
    except ValidationError:
        for m in msgs:
            decode_message(path, topic, model, m)
        raise SessionFormatError(f"{path}: topic {topic}: messages do not decode") from None


def decode_image(data: bytes) -> tuple[str, bytes, int]:
    """A ``foxglove.CompressedImage`` payload's (format, encoded image bytes, timestamp ns)."""
    from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage

    msg = CompressedImage.FromString(data)
    return str(msg.format), bytes(msg.data), int(msg.timestamp.ToNanoseconds())
