"""A dataset's ``info.json`` for the estimators, without torch: training, scoring (the physics
baseline scores with no torch loaded), export and the live predictor all read it here."""

from __future__ import annotations

from pathlib import Path

from estimators.errors import DataError
from schemas.dataset import INFO_FILE, DatasetInfo, load_dataset_info
from schemas.errors import SchemaError


def load_info(root: Path) -> DatasetInfo:
    """``root/info.json``, validated; a contract error becomes a :class:`DataError`."""
    try:
        return load_dataset_info(root / INFO_FILE)
    except SchemaError as exc:
        raise DataError(str(exc)) from exc
