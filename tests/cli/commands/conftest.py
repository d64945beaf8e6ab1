"""Fixtures shared by the command tests."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.estimators import fixtures_physics as fx


@pytest.fixture(scope="module")
def scoring_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny dataset for ``acq score`` and ``acq explain``: two train clips, one clip in each
    test split (trimmed at curation: 5 head and 2 tail frames), 32 px images."""
    params = fx.true_parameters(seed=5)
    root = tmp_path_factory.mktemp("cli") / "ds"
    return fx.write_dataset(
        root,
        {
            "train": fx.clips_for(["C_M1_T1_00", "L2_M1_T1_00"], 120, params, 1),
            "test_seen": fx.clips_for(["C_M1_T1_05"], 40, params, 2),
            "test_unseen": fx.clips_for(["C_M1_T2_00"], 40, params, 3),
        },
        trims={"test_seen": (5, 2), "test_unseen": (5, 2)},
        image_size=32,
    )
