"""Imported bags through the whole chain: manifest, curate, verify; and the curated force and
state of study-layout bags against the curation of the sessions they were made from.

Tolerance. The study's force publisher stamps 0, so an imported study bag has no force clock:
curation times the force by the bag's receive times, which lag the true instants by the
simulated delivery delay (0.4 ms on average, with spikes). The original session's force is
timed by its fitted device clock. After the 15 Hz low-pass, a millisecond moves the curated
force by at most |dF/dt| · 1 ms; the fixtures' forces change by well under 20 N/s, so 0.02 N
covers it. Everything the dVRK and the camera send keeps its clock (their stamps), so the state
matches to float32 rounding (1e-5). A study bag carries no camera latency, so both sides are
curated with none. At 100 Hz, see the test.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from acquisition.importers.rosbag_import import import_bag
from dataset.curate import curate_dataset
from dataset.shards import read_split
from dataset.verify import verify_dataset
from schemas.dataset import CurationParameters, QualityFlag
from schemas.features import STATE_FEATURES
from schemas.manifest import Split
from tests.acquisition.importers import fixtures_bags as fb
from tests.dataset import fixtures_curation as fx

PARAMS = CurationParameters(size=32, max_shard_rows=100)
ASSIGNMENT = {Split.TRAIN: ["C_M1_T1_02"], Split.TEST_SEEN: ["C_M1_T1_03"]}
FORCE_TOL_N = 0.02
POSITION = [STATE_FEATURES.index(n) for n in ("px", "py", "pz", "q3", "q3d")]
ANGLES = [
    STATE_FEATURES.index(n)
    for n in ("qx", "qy", "qz", "qw", "q1", "q2", "q4", "q5", "q6", "q1d", "q2d", "q4d")
]


def _curate(sessions: Path, out: Path) -> dict[Split, dict[str, np.ndarray]]:
    manifest = fx.write_manifest(sessions, ASSIGNMENT, out.parent / f"{out.name}-manifest.json")
    # A study bag carries no camera latency (a rig constant the curator knows); both sides are
    # curated without one so that their frames sit at the same instants.
    curate_dataset(manifest, out, PARAMS, camera_latency_s=0.0)
    report = verify_dataset(out)
    assert report.ok, str(report)
    tables = {}
    for split in ASSIGNMENT:
        t = read_split(out, split, ["state", "force", "flags", "clip"])
        tables[split] = {
            "state": np.array(t["state"].to_pylist(), dtype=np.float64),
            "force": np.array(t["force"].to_pylist(), dtype=np.float64),
            "flags": np.array(t["flags"].to_pylist()),
            "last": np.array(t["clip"].to_pylist()) != np.roll(np.array(t["clip"].to_pylist()), -1),
        }
    return tables


@pytest.fixture(scope="module")
def original(tmp_path_factory: pytest.TempPathFactory) -> dict[Split, dict[str, np.ndarray]]:
    root = tmp_path_factory.mktemp("orig")
    sessions = root / "sessions"
    sessions.mkdir()
    for p in (fb.CLIP_A, fb.CLIP_B):
        shutil.copy(p, sessions / p.name)
    return _curate(sessions, root / "dataset")


def _imported(root: Path, **layout: object) -> dict[Split, dict[str, np.ndarray]]:
    sessions = root / "sessions"
    for p in (fb.CLIP_A, fb.CLIP_B):
        index = int(p.stem.rsplit("_", 1)[1])
        bag = fb.study_bag(p, root / f"{p.stem.rsplit('_', 1)[0]}_{index}.bag", **layout)
        import_bag(bag, sessions)
    return _curate(sessions, root / "dataset")


def test_study_bags_curate_like_their_sessions(
    original: dict[Split, dict[str, np.ndarray]], tmp_path: Path
) -> None:
    imported = _imported(tmp_path)
    for split in ASSIGNMENT:
        a, b = original[split], imported[split]
        assert a["state"].shape == b["state"].shape
        np.testing.assert_allclose(b["state"], a["state"], atol=1e-5, rtol=1e-5)
        np.testing.assert_allclose(b["force"], a["force"], atol=FORCE_TOL_N)
        np.testing.assert_array_equal(b["flags"], a["flags"])


def test_hundred_hz_bags_curate_like_two_hundred_hz(
    original: dict[Split, dict[str, np.ndarray]], tmp_path: Path
) -> None:
    imported = _imported(tmp_path, psm_every=2)
    for split in ASSIGNMENT:
        a, b = original[split], imported[split]
        assert a["state"].shape == b["state"].shape
        # No PSM gap from the slower rate: flags as at 200 Hz, but for a clip's last frame,
        # which can fall after the last 100 Hz sample (flagged uncovered, never extrapolated).
        assert not np.any(b["flags"] & QualityFlag.PSM_GAP)
        inner = ~a["last"]
        np.testing.assert_array_equal(b["flags"][inner], a["flags"][inner])
        np.testing.assert_allclose(b["force"], a["force"], atol=FORCE_TOL_N)
        # Smooth signals (pose, joint positions) agree to the measurement noise: each rate keeps
        # a different share of the simulated noise below 15 Hz, a few µm and 1e-4 rad here.
        # Noisy signals (efforts, velocities) differ by that noise alone, which says nothing of
        # the import: for them, rows and flags are what "curates alike" means.
        d = np.abs(b["state"] - a["state"]).max(axis=0)
        assert d[POSITION].max() < 1e-5, d[POSITION]
        assert d[ANGLES].max() < 2e-4, d[ANGLES]
