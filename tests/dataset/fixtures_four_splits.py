"""The small curated dataset with all four splits of the plugin's ``forcekit_dataset`` (one
short simulated clip each, two in train), for the dataset card and the report tests."""

from __future__ import annotations

from forcekit_pytest.files import ASSIGNMENT, PARAMS, TRIMS, curate_four_splits
from forcekit_pytest.files import write_four_split_sessions as write_sessions

__all__ = ["ASSIGNMENT", "PARAMS", "TRIMS", "curate_four_splits", "write_sessions"]
