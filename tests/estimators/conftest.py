"""Fixtures of the estimators tests: one tiny synthetic dataset per session, one thread."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from tests.estimators.fixtures_frames import TinySpec, make_tiny_dataset

torch.set_num_threads(1)


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A dataset dir: 3 train clips in 2 shards, 1 val, 1 test_seen; 64 frames of 32x32 each."""
    return make_tiny_dataset(tmp_path_factory.mktemp("tiny-dataset"), TinySpec())
