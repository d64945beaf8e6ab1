"""Errors of the dataset stage; ``DatasetError`` is the root (the CLI maps it to exit code 4).

Every message names the file it is about, and the topic, record, rule or shard where it helps.
"""

from __future__ import annotations


class DatasetError(Exception):
    """Root of every error raised by ``dataset``."""


class SessionReadError(DatasetError, OSError):
    """A session file could not be opened or read (missing, unreadable, I/O error)."""


class SessionFormatError(DatasetError, ValueError):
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


class ManifestError(DatasetError, ValueError):
    """A split manifest cannot be built from the given sessions and rules."""


class RulesError(ManifestError):
    """A curator's rules file is unreadable or invalid."""


class NotEnoughClipsError(ManifestError):
    """A rule asks for more clips than the sessions root holds (after earlier rules)."""


class DuplicateClipError(ManifestError):
    """The same clip appears twice (two files, or two splits)."""


class OutsideRootError(ManifestError):
    """A session file resolves outside the sessions root (a link pointing away)."""


class CurationError(DatasetError):
    """Curation cannot proceed (bad output directory, a clip that yields nothing usable)."""


class SourceChangedError(CurationError):
    """A source session's bytes differ from the manifest's sha256."""


class SourceMismatchError(CurationError):
    """A source session's own metadata names another clip than its manifest entry."""


class OutputExistsError(CurationError, FileExistsError):
    """The output directory already holds a finished dataset."""
