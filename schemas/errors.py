"""The root of every error raised while validating a contract."""

from __future__ import annotations


class SchemaError(ValueError):
    """Input that breaks one of the file contracts; the message names the file and field."""
