"""A manifest's relative ``sessions_root`` means the folder beside the manifest, wherever the
command runs from."""

from __future__ import annotations

from pathlib import Path

import pytest

from dataset.curate import resolve_sessions_root
from schemas.manifest import SplitManifest


def test_a_relative_root_resolves_beside_the_manifest_even_if_the_cwd_has_one(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    project = tmp_path / "project"
    (project / "sessions").mkdir(parents=True)
    elsewhere = tmp_path / "elsewhere"
    (elsewhere / "sessions").mkdir(parents=True)  # a decoy in the working directory
    monkeypatch.chdir(elsewhere)
    manifest = SplitManifest(sessions_root="sessions", splits={})
    root = resolve_sessions_root(manifest, project / "manifest.json")
    assert root.resolve() == (project / "sessions").resolve()


def test_a_relative_root_that_does_not_exist_still_names_the_manifests_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    manifest = SplitManifest(sessions_root="missing", splits={})
    root = resolve_sessions_root(manifest, tmp_path / "data" / "manifest.json")
    assert root == tmp_path / "data" / "missing"


def test_an_absolute_root_is_taken_as_given(tmp_path: Path) -> None:
    manifest = SplitManifest(sessions_root=str(tmp_path / "abs"), splits={})
    assert resolve_sessions_root(manifest, Path("/x/manifest.json")) == tmp_path / "abs"
