"""Errors of the dataset stage; ``DatasetError`` is the root (the CLI maps it to exit code 4).

Every message names the file it is about, and the topic, record, rule or shard where it helps.
Errors of reading a session file are ``sessions.errors``'s (the CLI maps those to code 4 too).
"""

from __future__ import annotations


class DatasetError(Exception):
    """Root of every error raised by ``dataset``."""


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
