"""Reading a JSON contract file into its model, with errors that name the file and field."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TypeVar

from pydantic import BaseModel, ValidationError

from schemas.errors import SchemaError

M = TypeVar("M", bound=BaseModel)


def validation_messages(source: str, exc: ValidationError) -> str:
    """One ``source: field.path: message`` line per validation error."""
    return "\n".join(
        f"{source}: {'.'.join(str(p) for p in e['loc']) or '(top level)'}: {e['msg']}"
        for e in exc.errors()
    )


def load_json_model(path: Path, model: type[M], what: str) -> M:
    """Read ``path`` as JSON and validate it as ``model``; ``what`` names it in errors."""
    try:
        raw = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise SchemaError(f"{path}: cannot read {what}: {exc.strerror}") from exc
    except UnicodeDecodeError as exc:
        raise SchemaError(
            f"{path}: {what} is not UTF-8 text (byte {exc.start}: {exc.reason})"
        ) from exc
    try:
        return model.model_validate(json.loads(raw))
    except json.JSONDecodeError as exc:
        raise SchemaError(f"{path}: not valid JSON: {exc}") from exc
    except ValidationError as exc:
        raise SchemaError(validation_messages(str(path), exc)) from exc
