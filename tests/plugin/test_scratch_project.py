"""A lab's project outside the repository gets every fixture from an installed forcekit.

The test builds forcekit's wheel from this checkout (``pip wheel --no-deps
--no-build-isolation``, on a copy of the packages, so the checkout stays clean), installs it
into a fresh virtual environment whose only other packages are this interpreter's
dependencies (a ``.pth`` line adding its site-packages folder, so no editable install of
forcekit is active there), writes a small test file into an empty folder and runs pytest on it
with that environment's interpreter and no ``PYTHONPATH``: the plugin must be found through its
``pytest11`` entry point and forcekit imported from the wheel.
"""

from __future__ import annotations

import os
import shutil
import site
import subprocess
import sys
import textwrap
import tomllib
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
#: The distribution's packages, as pyproject lists them (so a new package cannot be missed).
PACKAGES = tuple(
    pattern.rstrip("*")
    for pattern in tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"][
        "packages"
    ]["find"]["include"]
)

LAB_TEST = textwrap.dedent(
    '''
    """A lab's tests: each forcekit fixture once."""
    import json
    from pathlib import Path

    import pytest
    from mcap.reader import make_reader

    import acquisition
    import forcekit_pytest
    from acquisition.recorder import record_session


    def test_the_plugin_comes_from_the_installed_wheel(request: pytest.FixtureRequest) -> None:
        assert request.config.pluginmanager.has_plugin("forcekit")
        for module in (forcekit_pytest, acquisition):
            assert "/venv/lib/" in module.__file__, module.__file__


    @pytest.mark.parametrize("forcekit_session", ["C_M1_T1_01", "Z2_M1_T1_02"], indirect=True)
    def test_session(forcekit_session: Path) -> None:
        with forcekit_session.open("rb") as f:
            meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
        assert forcekit_session.stem in meta["session"]["json"]


    def test_damaged_session(forcekit_damaged_session: Path, forcekit_session: Path) -> None:
        assert forcekit_damaged_session.read_bytes()[:8] == forcekit_session.read_bytes()[:8]
        assert not forcekit_damaged_session.read_bytes().endswith(b"\\x89MCAP0\\r\\n")


    def test_dataset(forcekit_dataset: Path) -> None:
        info = json.loads((forcekit_dataset / "info.json").read_text())
        assert sorted(info["splits"]) == ["test_seen", "test_unseen", "train", "val"]


    def test_rosbag(forcekit_rosbag: Path) -> None:
        from rosbags.highlevel import AnyReader

        with AnyReader([forcekit_rosbag]) as reader:
            assert "/force_sensor" in {c.topic for c in reader.connections}


    def test_rig(forcekit_rig, tmp_path: Path) -> None:
        rig = forcekit_rig(device="psm", silence=[(1.0, 1.0)])
        result = record_session(
            rig.rig_config, clip=rig.clip.clip, out_dir=tmp_path, duration_s=2.6,
            geometry=rig.clip.geometry, handle_signals=False,
        )
        assert result.path.exists()
        assert any("silent" in e for e in result.events)
    '''
)


def _run(argv: list[str], env: dict[str, str] | None = None, cwd: Path | None = None) -> str:
    proc = subprocess.run(
        argv, capture_output=True, text=True, env=env, cwd=cwd, timeout=240, check=False
    )
    assert proc.returncode == 0, f"{' '.join(argv)}:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return proc.stdout


def build_wheel(work: Path) -> Path:
    """forcekit's wheel, built from a copy of this checkout's packages into ``work/dist``."""
    src = work / "src"
    src.mkdir(parents=True)
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    for name in PACKAGES:
        shutil.copytree(ROOT / name, src / name, ignore=ignore)
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, src / name)
    dist = work / "dist"
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check"]
    _run([*pip, "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(dist), str(src)])
    (wheel,) = dist.glob("forcekit-*.whl")
    return wheel


@pytest.mark.slow
def test_a_scratch_project_uses_every_fixture_from_the_installed_wheel(tmp_path: Path) -> None:
    wheel = build_wheel(tmp_path)
    with zipfile.ZipFile(wheel) as zf:
        names = zf.namelist()
        entry_points = next(n for n in names if n.endswith(".dist-info/entry_points.txt"))
        assert "forcekit = forcekit_pytest.plugin" in zf.read(entry_points).decode()
    assert "forcekit_pytest/plugin.py" in names

    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)])
    python = venv / "bin" / "python"
    purelib = _run([str(python), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"])
    deps = [p for p in site.getsitepackages() if Path(p).is_dir()]
    (Path(purelib.strip()) / "forcekit-deps.pth").write_text("\n".join(deps) + "\n")
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "--python", str(python)]
    _run([*pip, "install", "-q", "--no-deps", "--no-index", str(wheel)])

    project = tmp_path / "lab-project"
    project.mkdir()
    (project / "test_lab.py").write_text(LAB_TEST)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTEST_ADDOPTS")}
    out = _run(
        [str(python), "-m", "pytest", "-q", "-p", "no:cacheprovider", "-W", "error"],
        env=env,
        cwd=project,
    )
    assert "7 passed" in out, out
