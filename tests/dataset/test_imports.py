"""Curation's import cost: every worker process (and the pool's fork server) imports
``dataset.curate``, so it must not pull in ``scipy`` (over a second of CPU, most of the start-up
of a worker); the joint-acceleration filter of the physics baseline neither. scipy is a
development dependency only (the tests' reference), so no shipped module may import it."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("schemas", "sessions", "acquisition", "dataset", "estimators", "cli", "forcekit_pytest")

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


def test_no_shipped_module_imports_scipy() -> None:
    found = []
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                    names = [node.module]
                else:
                    continue
                found += [
                    f"{path.relative_to(ROOT)}: {n}" for n in names if n.split(".")[0] == "scipy"
                ]
    assert found == []
