"""JSON Schema of each message, generated from the models, for the MCAP channels."""

from __future__ import annotations

import json

from schemas.messages import MESSAGE_TYPES, Message


def message_json_schema(model: type[Message]) -> dict[str, object]:
    """The JSON Schema (draft 2020-12) of one message model, titled with its schema name."""
    schema = model.model_json_schema(mode="serialization")
    schema["title"] = model.schema_name
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    return schema


def message_schema_bytes(schema_name: str) -> bytes:
    """The schema data of an MCAP ``jsonschema`` schema record, compact and deterministic."""
    model = MESSAGE_TYPES[schema_name]
    return json.dumps(message_json_schema(model), sort_keys=True, separators=(",", ":")).encode()
