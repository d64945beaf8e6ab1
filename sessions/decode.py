"""Decoding message payloads: JSON through the pydantic models of ``schemas/messages.py`` (the
models are contract 1's schemas), camera images through Foxglove's protobuf.

This is the one place a session file's JSON becomes Python objects: the reader's arrays,
``iter_decoded`` and inspection all decode here, so a message that breaks its schema is refused
the same way everywhere, with the file, topic and log time in the error. Camera frames are
found on their wire bytes where they are as a recorder writes them (``sessions.image_wire``).

Bulk decoding (``decode_columns``, the reader's arrays) validates a topic's messages in one
``validate_json`` call against a typed dict *derived from the model* (``row_adapter``: each
field's type and constraints, the model's ``extra`` setting), not into model instances: the
checks are the model's, but building a model per message cost about as much as parsing the
JSON (``bench/read.py``). Fields the message leaves out take the model's default
(``Columns``). A model with validators of its own is validated through the model itself.
Before pydantic, msgspec tries the topic against a struct derived from the model the same way
(``sessions.typed_rows``, about a quarter of the cost); whatever it refuses, pydantic decides.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import cache
from operator import attrgetter
from pathlib import Path
from typing import Annotated, Any, NotRequired

import msgspec
from pydantic import ConfigDict, TypeAdapter, ValidationError
from typing_extensions import TypedDict

from schemas.messages import Message
from sessions.errors import SessionFormatError
from sessions.image_wire import ImageFields, image_fields
from sessions.records import ChunkMessage
from sessions.typed_rows import has_own_validators, rows_decoder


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


@cache
def row_adapter(model: type[Message]) -> TypeAdapter[list[dict[str, Any]]]:
    """A validator of ``[message, ...]`` JSON into dicts with the checks of ``model``'s fields.

    Falls back to ``list[model]`` (then each model's fields as a dict) when the model has
    validators beyond its fields' types and constraints, which a typed dict would not run.
    """
    if has_own_validators(model):
        return _ModelRows(model)  # type: ignore[return-value]
    fields: dict[str, Any] = {}
    for name, info in model.model_fields.items():
        annotation: Any = info.annotation
        if info.metadata:
            annotation = Annotated[(annotation, *info.metadata)]
        fields[info.alias or name] = annotation if info.is_required() else NotRequired[annotation]
    make: Any = TypedDict
    row: Any = make(f"{model.__name__}Row", fields)
    row.__pydantic_config__ = ConfigDict(extra=model.model_config.get("extra") or "ignore")
    adapter: TypeAdapter[list[dict[str, Any]]] = TypeAdapter(list[row])
    return adapter


class _ModelRows:
    """``row_adapter``'s fallback: validate into the model, hand out each one's fields."""

    def __init__(self, model: type[Message]) -> None:
        self._adapter = _list_adapter(model)

    def validate_json(self, data: bytes) -> list[dict[str, Any]]:
        return [dict(m.__dict__) for m in self._adapter.validate_json(data)]


class Columns:
    """A topic's validated messages, read a field at a time (``columns["force_n"]``).

    ``rows`` are dicts (pydantic's), where a field a message leaves out reads as the model's
    default (shared, not copied: read only), or ``typed`` structs (msgspec's), whose every
    field is filled.
    """

    def __init__(self, model: type[Message], rows: list[Any], *, typed: bool = False) -> None:
        self.model = model
        self.rows = rows
        self.typed = typed

    def __len__(self) -> int:
        return len(self.rows)

    def __getitem__(self, name: str) -> list[Any]:
        info = self.model.model_fields[name]
        if self.typed:
            return list(map(attrgetter(name), self.rows))
        if info.is_required():
            return [r[name] for r in self.rows]
        default = info.get_default(call_default_factory=True)
        return [r.get(name, default) for r in self.rows]

    def first(self, name: str, fallback: Any) -> Any:
        """The first message's ``name`` (``fallback`` when there is none)."""
        return self[name][0] if self.rows else fallback


def decode_columns(
    path: Path, topic: str, model: type[Message], msgs: Sequence[ChunkMessage]
) -> Columns:
    """Every message of ``msgs`` validated against ``model``'s fields, in one pass over their
    JSON (msgspec's where it checks the model exactly, ``sessions.typed_rows``, else or where
    it refuses, pydantic's); on failure the messages are validated one by one to name the
    first bad one."""
    if not msgs:
        return Columns(model, [])
    joined = b"[" + b",".join(m.data for m in msgs) + b"]"
    decoder = rows_decoder(model)
    if decoder is not None:
        try:
            typed = decoder.decode(joined)
        except (msgspec.DecodeError, ValueError):  # not JSON, UTF-8 or the struct's
            pass  # pydantic decides
        else:
            if len(typed) == len(msgs):
                return Columns(model, typed, typed=True)
    try:
        rows = row_adapter(model).validate_json(joined)
    except ValidationError:
        rows = None
    if rows is None or len(rows) != len(msgs):  # a payload holding two values, say
        for m in msgs:
            decode_message(path, topic, model, m)
        raise SessionFormatError(f"{path}: topic {topic}: messages do not decode") from None
    return Columns(model, rows)


def image_payload(data: bytes) -> ImageFields:
    """A ``foxglove.CompressedImage`` payload's format, encoded image and timestamp (ns).

    The image is a view of ``data`` where the payload is as a recorder writes it
    (``sessions.image_wire``), else a copy that protobuf's decoder made; a payload protobuf
    refuses raises its ``DecodeError`` (a timestamp out of its range, ``ValueError``).
    """
    fields = image_fields(data)
    if fields is not None:
        return fields
    from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage

    msg = CompressedImage.FromString(data)
    return ImageFields(
        str(msg.format), memoryview(bytes(msg.data)), int(msg.timestamp.ToNanoseconds())
    )


def decode_image(data: bytes) -> tuple[str, bytes, int]:
    """A ``foxglove.CompressedImage`` payload's (format, encoded image bytes, timestamp ns)."""
    fmt, image, stamp = image_payload(data)
    return fmt, bytes(image), stamp
