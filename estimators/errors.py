"""Errors of the estimators stage; ``EstimatorError`` is the root (the CLI maps it to exit 5).

Every message names the file, run directory, split or field it is about.
"""

from __future__ import annotations


class EstimatorError(Exception):
    """Root of every error raised by ``estimators``."""


class DataError(EstimatorError, ValueError):
    """A dataset directory cannot feed a network: missing shards, bad rows, bad images."""


class ModelConfigError(EstimatorError, ValueError):
    """A model or training option is out of range or inconsistent."""


class CheckpointError(EstimatorError):
    """A checkpoint or pretrained-weights file cannot be read or does not fit the model."""


class RunDirError(EstimatorError):
    """A run directory is missing, incomplete, or would be overwritten."""
