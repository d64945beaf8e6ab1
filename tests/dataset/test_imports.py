"""Curation's import cost: every worker process (and the pool's fork server) imports
``dataset.curate``, so it must not pull in ``scipy`` (over a second of CPU, most of the start-up
of a worker); the joint-acceleration filter of the physics baseline neither."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

CHECK = """
import sys
import dataset.curate, dataset.align, dataset.resample, estimators.kinematics
print(sorted(m for m in sys.modules if m == "scipy" or m.startswith("scipy.")))
"""


def test_curation_and_kinematics_import_no_scipy() -> None:
    out = subprocess.run(
        [sys.executable, "-c", CHECK], capture_output=True, text=True, cwd=ROOT, check=True
    )
    assert out.stdout.strip() == "[]", out.stdout
