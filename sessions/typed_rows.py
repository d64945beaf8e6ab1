"""A topic's JSON messages decoded by msgspec into rows typed after their pydantic model.

The pydantic models are contract 1's schemas, and ``sessions.decode`` validates against them.
For the bulk decoding of a well-formed file they cost about 3 µs a message, most of what a
curation worker spends reading a session's streams; msgspec checks the same types and
constraints in C for about a quarter of that.

``row_struct`` derives a ``msgspec.Struct`` from a model where every field has an exact
msgspec counterpart: a scalar (``float``, ``int``, ``str``, ``bool``), a list of one, either
optional, with length and bound constraints, and the model's ``extra`` setting. Models with
anything else (validators, aliases, other types or constraints) get None and stay with pydantic.

msgspec is stricter than pydantic's lax mode: it takes no ``"1.5"`` for a float, no ``1.0`` for
an int, no ``0`` for a bool, no ``NaN``. What it refuses goes to pydantic, which accepts it or
refuses it as ever (with its own messages). What both accept, both read the same
(``tests/sessions/test_typed_rows.py``).
"""

from __future__ import annotations

import types
from collections.abc import Callable
from functools import cache
from typing import Annotated, Any, Union, cast, get_args, get_origin

import annotated_types as at
import msgspec
from pydantic import BaseModel

_SCALARS: frozenset[type] = frozenset({float, int, str, bool})
#: The annotated-types constraints pydantic records, by the msgspec.Meta argument of each.
_CONSTRAINTS: dict[type, str] = {
    at.MinLen: "min_length",
    at.MaxLen: "max_length",
    at.Ge: "ge",
    at.Gt: "gt",
    at.Le: "le",
    at.Lt: "lt",
}


def _plain(annotation: Any) -> Any:
    """The msgspec type of a scalar, a list of one, or either optional; None for others."""
    if annotation in _SCALARS:
        return annotation
    origin = get_origin(annotation)
    args = get_args(annotation)
    if origin in (Union, types.UnionType):
        inner = [a for a in args if a is not type(None)]
        if len(args) != 2 or len(inner) != 1 or get_origin(inner[0]) in (Union, types.UnionType):
            return None
        base = _plain(inner[0])
        return None if base is None else base | None
    if origin is list and len(args) == 1 and args[0] in _SCALARS:
        return types.GenericAlias(list, (args[0],))
    return None


def _field_type(annotation: Any, metadata: list[Any]) -> Any:
    """The msgspec type of a model field, constraints included; None where there is none."""
    base = _plain(annotation)
    if base is None:
        return None
    meta: dict[str, Any] = {}
    for item in metadata:
        key = _CONSTRAINTS.get(type(item))
        if key is None:
            return None
        meta[key] = getattr(item, key)
    if not meta:
        return base
    if get_origin(base) in (Union, types.UnionType):
        return None  # a constraint on an optional field: pydantic's reading of it is its own
    return Annotated[base, msgspec.Meta(**meta)]


def has_own_validators(model: type[BaseModel]) -> bool:
    """Whether ``model`` validates beyond its fields' types and constraints (which neither a
    typed dict nor a struct derived from its fields would run)."""
    decorators = model.__pydantic_decorators__
    return any(
        (
            decorators.validators,
            decorators.field_validators,
            decorators.root_validators,
            decorators.model_validators,
        )
    )


@cache
def row_struct(model: type[BaseModel]) -> type[msgspec.Struct] | None:
    """A ``msgspec.Struct`` with ``model``'s fields, or None if msgspec cannot check it exactly."""
    if has_own_validators(model):
        return None
    extra = model.model_config.get("extra") or "ignore"
    if extra not in ("forbid", "ignore"):
        return None
    fields: list[tuple[str, Any] | tuple[str, Any, Any]] = []
    for name, info in model.model_fields.items():
        if info.alias not in (None, name):
            return None
        kind = _field_type(info.annotation, info.metadata)
        if kind is None:
            return None
        if info.is_required():
            fields.append((name, kind))
        elif info.default_factory is not None:
            if info.default_factory_takes_validated_data:
                return None  # a default made from the other fields: pydantic's alone
            factory = cast(Callable[[], Any], info.default_factory)
            fields.append((name, kind, msgspec.field(default_factory=factory)))
        else:
            fields.append((name, kind, info.default))
    return msgspec.defstruct(
        f"{model.__name__}Row",
        fields,
        kw_only=True,
        forbid_unknown_fields=extra == "forbid",
        gc=False,  # rows hold only scalars and lists of them: no cycles to collect
    )


@cache
def rows_decoder(model: type[BaseModel]) -> msgspec.json.Decoder[list[Any]] | None:
    """A decoder of ``[message, ...]`` JSON into ``row_struct(model)`` rows (None: no struct)."""
    struct = row_struct(model)
    if struct is None:
        return None
    return msgspec.json.Decoder(list[struct])  # type: ignore[valid-type]
