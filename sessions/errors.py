"""Errors of the session file (contract 1, ``docs/session-file.md``): ``SessionError`` is the root.

Each subclasses the stdlib exception whose meaning it shares, so ``except OSError`` still
catches a failed write and ``except FileExistsError`` a refused overwrite. Every message names
the file, and the topic, record or byte offset where it helps.

The CLI maps the errors of making a session file (``SessionExistsError``, ``SessionWriteError``,
``RecoveryError``) to the acquisition exit code and every other one (reading) to the dataset's.
"""

from __future__ import annotations


class SessionError(Exception):
    """Root of every error raised by ``sessions``."""


class SessionExistsError(SessionError, FileExistsError):
    """A session file (or its ``.partial``) already exists; sessions are never overwritten."""


class SessionWriteError(SessionError, OSError):
    """Writing the session file failed (e.g. disk full); what was flushed before is readable."""


class RecoveryError(SessionError):
    """A file that cannot be recovered (not MCAP at all, or nothing readable in it)."""


class SessionReadError(SessionError, OSError):
    """A session file could not be opened or read (missing, unreadable, I/O error)."""


class SessionFormatError(SessionError, ValueError):
    """A session file's content breaks contract 1."""


class NotMcapError(SessionFormatError):
    """The file is not an MCAP file at all (wrong magic bytes)."""


class SessionDamagedError(SessionFormatError):
    """The file is truncated or damaged and ``strict`` forbids salvaging it."""


class SessionMetadataError(SessionFormatError):
    """The ``session`` (or ``simulation``) metadata record is missing or invalid."""


class MissingTopicError(SessionFormatError, LookupError):
    """A required topic is absent from the file (or has no messages)."""


class UnknownSchemaError(SessionFormatError):
    """A channel's schema is not one of contract 1's, or its encoding does not match."""
