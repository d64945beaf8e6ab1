"""The fixtures (entry point ``pytest11: forcekit``).

Files are generated on first use, once per test session, into one temporary folder
(``tmp_path_factory``), and shared: a test must not change them. Each is marked read-only and,
since a test running as root can write anyway, checked after every test that used it: a test
that changed, added or removed a file of a fixture fails in its teardown.

- ``forcekit_session``: the recorded session file (MCAP, contract 1) of a 2 s simulated clip,
  160×90 camera. Default clip ``C_M1_T1_01``; other conditions by indirect parametrisation:
  ``@pytest.mark.parametrize("forcekit_session", ["L2_M1_T1_01"], indirect=True)``.
- ``forcekit_session_factory``: ``factory(clip) -> Path``, for several sessions in one test.
- ``forcekit_damaged_session``: a 4 s session of the same clip (four 1 s chunks) cut in its third
  chunk (no footer) and with one bit flipped in its second, so a salvaging reader keeps the
  first second only (parametrisable like ``forcekit_session``).
- ``forcekit_dataset``: a tiny curated dataset (contract 4) with all four splits; the folder
  beside it holds its ``manifest.json`` and ``sessions/``.
- ``forcekit_rosbag``: a study-style ROS 1 bag (``C_M1_T1_1.bag``, dVRK 1.7 topics;
  parametrisable by clip name).
- ``forcekit_rig``: ``factory(clip=..., device=..., silence=[(start_s, duration_s)],
  garbage_hz=..., ...) -> SimulatedRig``: the fakes running on free loopback ports; they are
  stopped after the test and the test fails if a thread or socket of theirs is left.
"""

from __future__ import annotations

import functools
import os
import stat
from collections.abc import Callable, Iterator
from contextlib import ExitStack
from pathlib import Path
from typing import TYPE_CHECKING

import pytest

from forcekit_pytest import params
from forcekit_pytest.leaks import Snapshot

if TYPE_CHECKING:
    from acquisition.fakes.rig import SimulatedRig

Fingerprint = dict[str, tuple[int, int]]


def _fingerprint(root: Path) -> Fingerprint:
    """Relative path → (size, mtime ns) of every file under ``root`` (or of ``root`` itself)."""
    if root.is_file():
        st = root.stat()
        return {root.name: (st.st_size, st.st_mtime_ns)}
    out: Fingerprint = {}
    for dirpath, _, names in os.walk(root):
        for name in names:
            path = Path(dirpath) / name
            st = path.stat()
            out[str(path.relative_to(root))] = (st.st_size, st.st_mtime_ns)
    return out


def _read_only(root: Path) -> None:
    """Clear the write bits of every file under ``root`` (folders stay writable for clean-up)."""
    paths = [root] if root.is_file() else [p for p in root.rglob("*") if p.is_file()]
    for path in paths:
        mode = path.stat().st_mode
        path.chmod(mode & ~(stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH))


class ForcekitFiles:
    """The fixtures' files of one test session, built on first use under ``root``."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self._built: dict[str, tuple[Path, Fingerprint]] = {}

    def _get(self, key: str, build: Callable[[], Path]) -> Path:
        if key not in self._built:
            path = build()
            _read_only(path)
            self._built[key] = (path, _fingerprint(path))
        return self._built[key][0]

    def check(self, path: Path, fixture: str) -> None:
        """Fail when a file of ``path`` (handed out by ``fixture``) is no longer as built."""
        for built, print_ in self._built.values():
            if built == path:
                now = _fingerprint(path)
                if now != print_:
                    changed = sorted(set(now.items()) ^ set(print_.items()))
                    names = sorted({name for name, _ in changed})
                    pytest.fail(
                        f"{fixture}: the test changed the shared read-only files under {path}: "
                        + ", ".join(names[:5])
                    )

    def session(self, clip: str) -> Path:
        """``sessions/CLIP.mcap``."""
        from forcekit_pytest import files

        folder = self.root / "sessions"
        return self._get(f"session:{clip}", lambda: files.write_clip(folder, clip))

    def damaged(self, clip: str) -> Path:
        """``damaged/CLIP.mcap``: the 4 s session of ``clip`` cut and with a flipped bit."""
        from forcekit_pytest import files

        def build() -> Path:
            whole = files.write_clip(self.root / "damaged-source", clip, params.DAMAGED_SECONDS)
            return files.damage(whole, self.root / "damaged" / f"{clip}.mcap")

        return self._get(f"damaged:{clip}", build)

    def dataset(self) -> Path:
        """``four-splits/dataset``."""
        from forcekit_pytest import files

        def build() -> Path:
            _, out, _ = files.curate_four_splits(self.root / "four-splits")
            return out

        return self._get("dataset", build)

    def rosbag(self, clip: str) -> Path:
        """``rosbags/C_M1_T1_1.bag`` (the study's naming)."""
        from forcekit_pytest import files
        from forcekit_pytest.rosbag import bag_name, write_study_bag

        def build() -> Path:
            sim = files.simulated(clip)
            return write_study_bag(sim, self.root / "rosbags" / bag_name(sim))

        return self._get(f"rosbag:{clip}", build)


@pytest.fixture(scope="session")
def forcekit_files(tmp_path_factory: pytest.TempPathFactory) -> ForcekitFiles:
    """The session-wide store behind the file fixtures (one temporary folder)."""
    return ForcekitFiles(tmp_path_factory.mktemp("forcekit"))


def _clip_of(request: pytest.FixtureRequest) -> str:
    clip = getattr(request, "param", params.DEFAULT_CLIP)
    if not isinstance(clip, str):
        raise TypeError(f"{request.fixturename}: parametrise with a clip name, not {clip!r}")
    return clip


def _lend(files: ForcekitFiles, path: Path, fixture: str) -> Iterator[Path]:
    """A file fixture's body: hand ``path`` to the test, then fail it if it changed the file."""
    yield path
    files.check(path, fixture)


@pytest.fixture
def forcekit_session(
    request: pytest.FixtureRequest, forcekit_files: ForcekitFiles
) -> Iterator[Path]:
    """A recorded session file (read-only) of a 2 s simulated clip; see the module docstring."""
    path = forcekit_files.session(_clip_of(request))
    yield from _lend(forcekit_files, path, "forcekit_session")


@pytest.fixture
def forcekit_session_factory(forcekit_files: ForcekitFiles) -> Iterator[Callable[[str], Path]]:
    """``factory(clip) -> Path``: the session file of any clip (read-only)."""
    handed: list[Path] = []

    def factory(clip: str = params.DEFAULT_CLIP) -> Path:
        path = forcekit_files.session(clip)
        handed.append(path)
        return path

    yield factory
    for path in handed:
        forcekit_files.check(path, "forcekit_session_factory")


@pytest.fixture
def forcekit_damaged_session(
    request: pytest.FixtureRequest, forcekit_files: ForcekitFiles
) -> Iterator[Path]:
    """A 4 s session cut in its third chunk, a bit flipped in its second (read-only)."""
    path = forcekit_files.damaged(_clip_of(request))
    yield from _lend(forcekit_files, path, "forcekit_damaged_session")


@pytest.fixture
def forcekit_dataset(forcekit_files: ForcekitFiles) -> Iterator[Path]:
    """A tiny curated dataset with all four splits (read-only; manifest and sessions beside)."""
    yield from _lend(forcekit_files, forcekit_files.dataset(), "forcekit_dataset")


@pytest.fixture
def forcekit_rosbag(
    request: pytest.FixtureRequest, forcekit_files: ForcekitFiles
) -> Iterator[Path]:
    """A study-style ROS 1 bag of a 2 s simulated clip (read-only)."""
    path = forcekit_files.rosbag(_clip_of(request))
    yield from _lend(forcekit_files, path, "forcekit_rosbag")


RigFactory = Callable[..., "SimulatedRig"]


@pytest.fixture
def forcekit_rig() -> Iterator[RigFactory]:
    """``factory(clip="C_M1_T1_01", *, device="force_sensor", silence=(), errors=(),
    garbage_hz=0, wrong_header_hz=0, truncate_p=0, duplicate_p=0, seconds=2.0,
    size=(160, 90)) -> SimulatedRig``.

    Starts the fakes of ``clip`` on free loopback ports (faults on ``device``; ``silence`` and
    ``errors`` are ``(start_s, duration_s)`` windows of the fake's clock, the rates in Hz);
    ``rig.rig_config`` records from them. Every rig started is stopped after the test, which
    then fails if the fakes left a thread or a socket behind.
    """
    from forcekit_pytest.rig import start_rig

    before = Snapshot.take()
    with ExitStack() as stack:
        yield functools.partial(start_rig, stack)
    leaks = before.leaks()
    if leaks:
        pytest.fail(f"forcekit_rig: the fakes were stopped but left {leaks}")
