"""Per-clip jobs as Ray tasks: curation and simulation through Ray equal the local pool's.

One local Ray of 2 CPUs serves the whole module (its start-up costs seconds); the commands
find it already joined and leave it running. Ray's driver keeps threads and sockets of its
own for as long as it is joined, hence ``allow_leaks``.
"""

from __future__ import annotations

import hashlib
import shutil
import sys
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType

import pytest
from typer.testing import CliRunner

from cli.app import app
from dataset.curate import CurationEvent, curate_dataset
from dataset.errors import SourceMismatchError
from dataset.ray_executor import RayBackend, RayExecutor, RayUnavailableError, import_ray
from schemas.conditions import ClipName
from schemas.dataset import CurationParameters
from schemas.manifest import Split
from sessions.reader import SessionReader
from tests.dataset import fixtures_curation as fx

pytestmark = pytest.mark.allow_leaks

ASSIGNMENT = {Split.TRAIN: ["C_M1_T1_01", "C_M1_T1_02"], Split.VAL: ["L2_M1_T1_01"]}
CLIPS = [c for clips in ASSIGNMENT.values() for c in clips]
PARAMS = CurationParameters(size=32, max_shard_rows=50)


@pytest.fixture(scope="module")
def ray_cluster() -> Iterator[ModuleType]:
    ray = pytest.importorskip("ray")
    ray.init(
        num_cpus=2,
        include_dashboard=False,
        logging_level="WARNING",
        object_store_memory=100 * 1024 * 1024,
    )
    try:
        yield ray
    finally:
        ray.shutdown()


@pytest.fixture(scope="module")
def sessions(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("ray-sessions")
    for clip in CLIPS:
        fx.write_clip(root, clip)
    return root


@pytest.fixture(scope="module")
def manifest(sessions: Path) -> Path:
    return fx.write_manifest(sessions, ASSIGNMENT, sessions.parent / "manifest.json")


@pytest.fixture(scope="module")
def pooled(manifest: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("pooled") / "dataset"
    curate_dataset(manifest, out, PARAMS, workers=2)
    return out


def _hashes(out: Path) -> dict[str, str]:
    return {
        str(p.relative_to(out)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(out.rglob("*"))
        if p.is_file()
    }


def test_curation_through_ray_equals_the_pool_byte_for_byte(
    ray_cluster: ModuleType, manifest: Path, pooled: Path, tmp_path: Path
) -> None:
    out = tmp_path / "ray"
    result = CliRunner().invoke(
        app,
        [
            *("curate", "--manifest", str(manifest), "--out", str(out), "--size", "32"),
            *("--max-shard-rows", "50", "--workers", "2", "--executor", "ray"),
        ],
    )
    assert result.exit_code == 0, result.output
    assert _hashes(out) == _hashes(pooled)
    assert ray_cluster.is_initialized()  # the command used the joined Ray and left it up


def test_frame_progress_comes_back_through_the_actor(
    ray_cluster: ModuleType, manifest: Path, tmp_path: Path
) -> None:
    events: list[CurationEvent] = []
    with RayBackend() as backend:
        info = curate_dataset(
            manifest, tmp_path / "out", PARAMS, executor=backend, on_event=events.append
        )
    rows = {s.clip.name: s.rows for s in info.sources}
    last: dict[str, CurationEvent] = {}
    order: list[str] = []
    for e in events:
        if e.kind == "frames":
            assert e.clip not in order, f"frames of {e.clip} after its clip event"
            last[e.clip] = e
        elif e.kind == "clip":
            order.append(e.clip)
    assert {c: (e.done, e.total) for c, e in last.items()} == {c: (n, n) for c, n in rows.items()}


def test_a_task_failing_on_one_clip_names_it_and_leaves_no_shard(
    ray_cluster: ModuleType, sessions: Path, tmp_path: Path
) -> None:
    copy = tmp_path / "sessions"
    shutil.copytree(sessions, copy)
    # C_M1_T1_02's file now holds C_M1_T1_01's recording; its hash is updated to match.
    shutil.copyfile(copy / "C_M1_T1_01.mcap", copy / "C_M1_T1_02.mcap")
    manifest = fx.write_manifest(copy, ASSIGNMENT, tmp_path / "manifest.json")
    out = tmp_path / "out"
    with RayBackend() as backend, pytest.raises(SourceMismatchError, match="clip C_M1_T1_02: "):
        curate_dataset(manifest, out, PARAMS, executor=backend)
    assert not list(out.rglob("shard-*.parquet"))
    # No partial shard; a cancelled task still writing its clip's cache when the run ended may
    # leave that cache's temporary in .work/, which the next run removes before it starts.
    assert not [p for p in out.rglob("*.tmp") if ".work" not in p.parts]
    assert not (out / "info.json").exists()


class _StopError(Exception):
    pass


def test_a_run_interrupted_under_ray_resumes(
    ray_cluster: ModuleType, manifest: Path, pooled: Path, tmp_path: Path
) -> None:
    out = tmp_path / "resumed"
    done: list[str] = []

    def stop_after_one(e: CurationEvent) -> None:
        if e.kind == "clip":
            done.append(e.clip)
            raise _StopError

    with RayBackend() as backend, pytest.raises(_StopError):
        curate_dataset(manifest, out, PARAMS, executor=backend, on_event=stop_after_one)
    assert not (out / "info.json").exists()
    assert not list(out.rglob("shard-*.parquet"))
    kept = {p.stem for p in (out / ".work").glob("*.arrow")}
    assert set(done) <= kept

    events: list[CurationEvent] = []
    with RayBackend() as backend:
        curate_dataset(manifest, out, PARAMS, executor=backend, on_event=events.append)
    cached = {e.clip for e in events if e.kind == "clip" and "cached" in e.detail}
    assert cached == kept
    assert _hashes(out) == _hashes(pooled)


def _fail(clip: str) -> str:
    raise SourceMismatchError(f"clip {clip}: refused")


def test_the_executor_returns_results_and_the_tasks_own_errors(ray_cluster: ModuleType) -> None:
    pool = RayExecutor()
    try:
        assert list(pool.map(pow, [2, 3], [5, 2])) == [32, 9]
        with pytest.raises(SourceMismatchError, match=r"^clip C_M1_T1_07: refused$"):
            pool.submit(_fail, "C_M1_T1_07").result()
    finally:
        pool.shutdown()


def test_simulate_runs_its_clips_as_ray_tasks(ray_cluster: ModuleType, tmp_path: Path) -> None:
    names = ["C_M1_T1_01", "Z1_M2_T2_03"]
    result = CliRunner().invoke(
        app,
        [
            *("simulate", "--out", str(tmp_path), "--clip", names[0], "--clip", names[1]),
            *("--clip-seconds", "1", "--size", "64x36", "--workers", "2", "--executor", "ray"),
        ],
    )
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"{n}.mcap" for n in names]
    for name in names:
        with SessionReader(tmp_path / f"{name}.mcap") as reader:
            assert reader.info.clip == ClipName.parse(name)


def test_bags_import_as_ray_tasks_with_the_same_bytes_as_in_process(
    ray_cluster: ModuleType, tmp_path: Path
) -> None:
    from tests.acquisition.importers import fixtures_bags as fb

    bags = tmp_path / "bags"
    bags.mkdir()
    fb.study_bag(fb.CLIP_A, bags / "C_M1_T1_2.bag")
    fb.study_bag(fb.CLIP_B, bags / "C_M1_T1_03.bag")
    outs = {}
    for how in ("process", "ray"):
        out = tmp_path / how
        result = CliRunner().invoke(
            app,
            [
                *("import", "rosbag", str(bags), "--out", str(out)),
                "--workers",
                "2",
                "--executor",
                how,
            ],
        )
        assert result.exit_code == 0, result.output
        outs[how] = _hashes(out)
    assert sorted(outs["ray"]) == ["C_M1_T1_02.mcap", "C_M1_T1_03.mcap"]
    assert outs["ray"] == outs["process"]


def test_without_ray_the_executor_is_one_clear_line(
    monkeypatch: pytest.MonkeyPatch, manifest: Path, tmp_path: Path
) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)
    with pytest.raises(RayUnavailableError, match=r"forcekit\[ray\]"):
        import_ray()
    result = CliRunner().invoke(
        app,
        ["curate", "--manifest", str(manifest), "--out", str(tmp_path / "o"), "--executor", "ray"],
    )
    assert result.exit_code == 2
    errors = [line for line in result.output.splitlines() if line.startswith("error:")]
    assert errors == [
        "error: --executor ray needs Ray, which is not installed (pip install 'forcekit[ray]')"
    ]
    assert "Traceback" not in result.output
