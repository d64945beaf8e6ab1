"""Curated columns built from buffers equal what ``pa.array`` builds, and curating a clip imports
no pandas (``pa.array``'s first call and ``pq.read_table`` would)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa

from dataset import columns as cols

ROOT = Path(__file__).resolve().parents[2]


def test_columns_equal_pa_array() -> None:
    values = np.arange(12, dtype=np.float64).reshape(4, 3) / 7
    got = cols.fixed_list(values, 3)
    want = pa.FixedSizeListArray.from_arrays(pa.array(values.astype(np.float32).ravel()), 3)
    assert got.equals(want) and got.type == pa.list_(pa.float32(), 3)
    ints = np.array([3, -1, 7], dtype=np.int64)
    assert cols.numeric(ints, np.int32).equals(pa.array(ints.astype(np.int32)))
    blobs = [b"\x89PNG", b"", b"xyz" * 100]
    assert cols.binary(blobs).equals(pa.array(blobs, type=pa.binary()))
    names = ["C_M1_T1_01_000000.png", "é", ""]
    assert cols.strings(names).equals(pa.array(names, type=pa.string()))
    assert cols.repeated("L2", 3).equals(pa.array(["L2"] * 3, type=pa.string()))
    assert cols.repeated("L2", 0).equals(pa.array([], type=pa.string()))
    for array in (got, cols.binary(blobs), cols.repeated("L2", 3)):
        array.validate(full=True)
        assert array.null_count == 0


CURATE = """
import sys
from pathlib import Path
from dataset.curate import curate_dataset
from schemas.dataset import CurationParameters
curate_dataset(Path(sys.argv[1]), Path(sys.argv[2]), CurationParameters(size=32))
print("pandas" in sys.modules)
"""


def test_curation_imports_no_pandas(tmp_path: Path) -> None:
    from schemas.manifest import Split
    from tests.dataset import fixtures_curation as fxc

    sessions = tmp_path / "sessions"
    fxc.write_clip(sessions, "C_M1_T1_01", seconds=1.0)
    manifest = fxc.write_manifest(sessions, {Split.TRAIN: ["C_M1_T1_01"]}, tmp_path / "m.json")
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
    }
    out = subprocess.run(
        [sys.executable, "-c", CURATE, str(manifest), str(tmp_path / "out")],
        capture_output=True,
        text=True,
        env=env,
        check=True,
        timeout=120,
    )
    assert out.stdout.strip() == "False", out.stderr
