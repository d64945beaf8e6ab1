"""``sessions`` depends on ``schemas`` alone among the project's packages."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
OTHERS = {"acquisition", "dataset", "estimators", "cli", "bench", "tests"}


def test_sessions_imports_no_other_stage() -> None:
    bad = []
    for path in sorted((ROOT / "sessions").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            names: list[str] = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [node.module]
            bad += [f"{path.relative_to(ROOT)}: {n}" for n in names if n.split(".")[0] in OTHERS]
    assert bad == []
