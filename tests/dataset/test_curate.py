"""``curate_dataset`` end to end on short simulated sessions."""

from __future__ import annotations

import dataclasses
import hashlib
import shutil
from collections.abc import Iterator
from concurrent.futures import CancelledError, ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from dataset.align import align_clip
from dataset.curate import CurationEvent, curate_clip, curate_dataset, run_job
from dataset.errors import (
    CurationError,
    OutputExistsError,
    SourceChangedError,
    SourceMismatchError,
)
from dataset.images import decode
from dataset.jobs import (
    WORK_DIR,
    ClipJob,
    RunChecks,
    commit_cached,
    load_cached,
    plan_jobs,
    read_cached_rows,
)
from dataset.shards import read_split
from dataset.stats import RunningStats
from schemas.dataset import CurationParameters, DatasetInfo, QualityFlag, load_dataset_info
from schemas.manifest import Split, SplitManifest, Trim, load_manifest
from sessions.reader import RawMessage, SessionReader
from tests.dataset import fixtures_curation as fx

ASSIGNMENT = {
    Split.TRAIN: ["C_M1_T1_01", "C_M1_T1_02"],
    Split.VAL: ["L2_M1_T1_01"],
    Split.TEST_UNSEEN: ["R1_M1_T1_01"],
}
TRIMS = {Split.TEST_UNSEEN: Trim(head_frames=5, tail_frames=3)}
PARAMS = CurationParameters(size=32, max_shard_rows=100)


@pytest.fixture(scope="module")
def sessions(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("sessions")
    for clips in ASSIGNMENT.values():
        for clip in clips:
            fx.write_clip(root, clip)
    return root


@pytest.fixture(scope="module")
def manifest(sessions: Path) -> Path:
    return fx.write_manifest(sessions, ASSIGNMENT, sessions.parent / "manifest.json", TRIMS)


@pytest.fixture(scope="module")
def built(manifest: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, DatasetInfo]:
    out = tmp_path_factory.mktemp("built") / "dataset"
    return out, curate_dataset(manifest, out, PARAMS)


def _shard_hashes(out: Path) -> dict[str, str]:
    return {
        str(p.relative_to(out)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(out.rglob("*.parquet"))
    }


def test_layout_info_and_manifest_copy(built: tuple[Path, DatasetInfo], manifest: Path) -> None:
    out, info = built
    assert load_dataset_info(out / "info.json") == info
    assert (out / "manifest.json").read_bytes() == manifest.read_bytes()
    assert not (out / ".work").exists()
    frames = 60  # 2 s at 30 Hz
    assert info.splits[Split.TRAIN].rows == 2 * frames
    assert info.splits[Split.TEST_UNSEEN].rows == frames - 8
    assert info.trims[Split.TEST_UNSEEN] == (5, 3)
    assert info.image_size == (32, 32)
    assert info.fps == pytest.approx(30.0, rel=0.01)
    for shard in info.shards:
        data = (out / shard.path).read_bytes()
        assert hashlib.sha256(data).hexdigest() == shard.sha256
        assert len(data) == shard.size_bytes
        assert shard.rows <= PARAMS.max_shard_rows
    src = {s.clip.name: s for s in info.sources}
    assert src["C_M1_T1_01"].crop_box == fx.simulated("C_M1_T1_01").geometry.tissue_crop_box
    assert set(src["C_M1_T1_01"].clock_fit) == {"force_sensor", "psm", "camera"}


def test_train_statistics_equal_a_direct_computation(built: tuple[Path, DatasetInfo]) -> None:
    out, info = built
    train = read_split(out, Split.TRAIN, columns=["state", "force", "torque"])
    for key in ("state", "force", "torque"):
        x = np.stack(train.column(key).to_numpy(zero_copy_only=False)).astype(np.float64)
        stats = info.stats[key]
        assert stats.count == x.shape[0]
        assert stats.mean == pytest.approx(x.mean(axis=0).tolist(), rel=1e-9, abs=1e-12)
        assert stats.std == pytest.approx(x.std(axis=0).tolist(), rel=1e-6, abs=1e-12)
        assert stats.min == x.min(axis=0).tolist()
        assert stats.max == x.max(axis=0).tolist()


def test_rows_are_frames_in_order_with_trims(built: tuple[Path, DatasetInfo]) -> None:
    out, _info = built
    test = read_split(out, Split.TEST_UNSEEN)
    frames = test.column("frame_index").to_pylist()
    assert frames == list(range(5, 57))
    ts = np.asarray(test.column("timestamp").to_numpy())
    assert np.all(np.diff(ts) > 0.02)
    assert set(test.column("condition").to_pylist()) == {"R1"}
    img = decode(test.column("image")[0]["bytes"].as_py(), "row 0")
    assert img.shape == (32, 32, 3)
    sim = fx.simulated("R1_M1_T1_01")
    assert np.abs(ts - sim.camera.t_s[5:57]).max() < 1e-3  # the frames' true instants


@pytest.mark.allow_leaks  # datasets' tqdm monitor thread
def test_datasets_and_duckdb_read_the_output(built: tuple[Path, DatasetInfo]) -> None:
    import datasets
    import duckdb

    out, info = built
    ds = datasets.load_dataset(
        "parquet",
        data_files={"val": str(out / "data" / "val" / "*.parquet")},
        cache_dir=str(out.parent / "hf-cache"),
    )["val"]
    assert ds.num_rows == info.splits[Split.VAL].rows
    assert ds[0]["image"].size == (32, 32)
    n = duckdb.sql(f"SELECT count(*) FROM '{out}/data/*/*.parquet'").fetchall()
    assert n == [(sum(s.rows for s in info.splits.values()),)]


def test_same_inputs_same_bytes_also_on_a_process_pool(
    built: tuple[Path, DatasetInfo], manifest: Path, tmp_path: Path
) -> None:
    out, _info = built
    again = tmp_path / "again"
    curate_dataset(manifest, again, PARAMS, workers=2)
    assert _shard_hashes(again) == _shard_hashes(out)
    assert (again / "info.json").read_bytes() == (out / "info.json").read_bytes()


def test_any_concurrent_futures_executor_gives_the_same_bytes(
    built: tuple[Path, DatasetInfo], manifest: Path, tmp_path: Path
) -> None:
    out, _info = built
    again = tmp_path / "threads"
    events: list[CurationEvent] = []
    with ThreadPoolExecutor(2) as pool:
        curate_dataset(manifest, again, PARAMS, executor=pool, on_event=events.append)
    assert _shard_hashes(again) == _shard_hashes(out)
    assert (again / "info.json").read_bytes() == (out / "info.json").read_bytes()
    assert sorted(e.clip for e in events if e.kind == "clip") == sorted(
        c for clips in ASSIGNMENT.values() for c in clips
    )


class _StopError(Exception):
    pass


def test_an_interrupted_run_leaves_no_shard_and_the_next_finishes(
    built: tuple[Path, DatasetInfo], manifest: Path, tmp_path: Path
) -> None:
    out, _info = built
    target = tmp_path / "resumed"
    done: list[str] = []

    def stop_after_two(e: CurationEvent) -> None:
        if e.kind == "clip":
            done.append(e.clip)
            if len(done) == 2:
                raise _StopError

    with pytest.raises(_StopError):
        curate_dataset(manifest, target, PARAMS, on_event=stop_after_two)
    assert not list(target.rglob("*.parquet")) or not (target / "data").exists()
    assert len(list((target / ".work").glob("*.arrow"))) == 2
    assert not (target / "info.json").exists()

    events: list[CurationEvent] = []
    curate_dataset(manifest, target, PARAMS, on_event=events.append)
    cached = [e.clip for e in events if e.kind == "clip" and "cached" in e.detail]
    assert cached == done
    assert _shard_hashes(target) == _shard_hashes(out)
    assert not (target / ".work").exists()


def test_rerunning_on_the_finished_dataset_says_complete_and_changes_nothing(
    built: tuple[Path, DatasetInfo], manifest: Path
) -> None:
    out, info = built
    before = {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()}
    events: list[CurationEvent] = []
    again = curate_dataset(manifest, out, PARAMS, on_event=events.append)
    assert again == info
    assert [e.kind for e in events] == ["complete"]
    assert events[0].detail.startswith("complete: ")
    assert {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()} == before


def test_a_finished_dataset_of_other_parameters_or_damaged_is_refused(
    built: tuple[Path, DatasetInfo], manifest: Path, tmp_path: Path
) -> None:
    out, _info = built
    with pytest.raises(OutputExistsError, match=r"already holds a dataset .* other parameters"):
        curate_dataset(manifest, out, PARAMS.model_copy(update={"size": 48}))
    damaged = tmp_path / "damaged"
    shutil.copytree(out, damaged)
    shard = sorted(damaged.rglob("shard-*.parquet"))[0]
    data = bytearray(shard.read_bytes())
    data[len(data) // 2] ^= 0xFF
    shard.write_bytes(bytes(data))
    with pytest.raises(OutputExistsError, match=r"is damaged \(data/"):
        curate_dataset(manifest, damaged, PARAMS)


def test_a_manifest_with_swapped_paths_is_refused_by_the_sessions_own_metadata(
    sessions: Path, tmp_path: Path
) -> None:
    manifest = fx.write_manifest(sessions, ASSIGNMENT, tmp_path / "manifest.json")
    raw = SplitManifest.model_validate_json(manifest.read_text())
    train, val = raw.splits[Split.TRAIN][0], raw.splits[Split.VAL][0]
    raw.splits[Split.TRAIN][0] = train.model_copy(update={"path": val.path, "sha256": val.sha256})
    raw.splits[Split.VAL][0] = val.model_copy(update={"path": train.path, "sha256": train.sha256})
    manifest.write_text(raw.model_dump_json())
    with pytest.raises(
        SourceMismatchError,
        match=r"^clip C_M1_T1_01: .*L2_M1_T1_01\.mcap records clip L2_M1_T1_01 .*"
        r"configuration L2 \(manifest: C\)",
    ):
        curate_dataset(manifest, tmp_path / "out", PARAMS)
    assert not (tmp_path / "out" / ".work").exists()  # nothing was curated: nothing kept


def test_a_failed_run_says_where_the_clips_it_finished_wait(sessions: Path, tmp_path: Path) -> None:
    copy = tmp_path / "sessions"
    shutil.copytree(sessions, copy)
    manifest = fx.write_manifest(copy, ASSIGNMENT, tmp_path / "manifest.json")
    with open(copy / "R1_M1_T1_01.mcap", "ab") as f:  # the last clip of the manifest
        f.write(b"\0")
    out = tmp_path / "out"
    with pytest.raises(SourceChangedError) as caught:
        curate_dataset(manifest, out, PARAMS)
    message = str(caught.value)
    assert message.startswith("clip R1_M1_T1_01: ")
    assert f"kept in {out / '.work'}: a rerun resumes from them" in message
    assert len(list((out / ".work").glob("*.arrow"))) == 3


def test_a_changed_source_is_refused_naming_clip_and_file(sessions: Path, tmp_path: Path) -> None:
    copy = tmp_path / "sessions"
    shutil.copytree(sessions, copy)
    manifest = fx.write_manifest(copy, ASSIGNMENT, tmp_path / "manifest.json")
    with open(copy / "L2_M1_T1_01.mcap", "ab") as f:
        f.write(b"\0")
    with pytest.raises(SourceChangedError, match=r"clip L2_M1_T1_01: .*L2_M1_T1_01\.mcap"):
        curate_dataset(manifest, tmp_path / "out", PARAMS)
    assert not list((tmp_path / "out").rglob("shard-*.parquet"))


def _one_job(copy: Path, tmp_path: Path) -> ClipJob:
    manifest = fx.write_manifest(copy, ASSIGNMENT, tmp_path / "manifest.json")
    jobs = plan_jobs(load_manifest(manifest), copy, PARAMS, tmp_path / "out" / WORK_DIR)
    return next(j for j in jobs if j.clip == "L2_M1_T1_01")


@pytest.mark.filterwarnings("ignore:.*damaged or truncated")
def test_a_source_cut_short_is_refused_as_changed_and_nothing_is_cached(
    sessions: Path, tmp_path: Path
) -> None:
    # The hash is checked beside reading: whatever reading the cut file does (salvage, or an
    # error of its own), the changed source is what is reported, and no result is cached.
    copy = tmp_path / "sessions"
    shutil.copytree(sessions, copy)
    job = _one_job(copy, tmp_path)
    data = job.source.read_bytes()
    job.source.write_bytes(data[: len(data) // 2])
    with pytest.raises(SourceChangedError, match="L2_M1_T1_01"):
        run_job(job)
    assert not job.cache_path.exists()


def test_a_cached_clip_whose_source_changed_is_refused(sessions: Path, tmp_path: Path) -> None:
    copy = tmp_path / "sessions"
    shutil.copytree(sessions, copy)
    job = _one_job(copy, tmp_path)
    first = run_job(job)
    assert job.cache_path.exists() and not first.cached
    assert run_job(job).cached
    with open(job.source, "ab") as f:
        f.write(b"\0")
    with pytest.raises(SourceChangedError, match="the source changed"):
        run_job(job)


def _fail_to_hash(path: Path, **_kw: object) -> str:
    raise AssertionError(f"{path} was hashed by the task")


def test_a_job_the_run_checks_hashes_nothing_and_leaves_its_rows_pending(
    sessions: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    copy = tmp_path / "sessions"
    shutil.copytree(sessions, copy)
    job = dataclasses.replace(_one_job(copy, tmp_path), checked_by_run=True)
    monkeypatch.setattr("dataset.jobs.sha256_file", _fail_to_hash)
    summary = run_job(job)
    assert job.pending_path.exists() and not job.cache_path.exists()
    assert load_cached(job) is None  # nothing pending is trusted
    commit_cached(job)
    assert not job.pending_path.exists()
    cached = load_cached(job)
    assert cached is not None and cached.cached and cached.rows == summary.rows
    assert read_cached_rows(job).num_rows == summary.rows
    assert run_job(job).cached  # a committed clip is reused, still without hashing


def test_run_checks_name_the_changed_source_and_stop_when_closed(
    sessions: Path, tmp_path: Path
) -> None:
    copy = tmp_path / "sessions"
    shutil.copytree(sessions, copy)
    manifest = fx.write_manifest(copy, ASSIGNMENT, tmp_path / "manifest.json")
    jobs = plan_jobs(load_manifest(manifest), copy, PARAMS, tmp_path / "out" / WORK_DIR)
    with open(copy / "L2_M1_T1_01.mcap", "ab") as f:
        f.write(b"\0")
    checks = RunChecks(jobs)
    try:
        by_clip = {j.clip: j for j in jobs}
        checks.wait(by_clip["C_M1_T1_01"])
        with pytest.raises(SourceChangedError, match=r"^clip L2_M1_T1_01: "):
            checks.wait(by_clip["L2_M1_T1_01"])
        assert isinstance(checks.first_failure(), SourceChangedError)
    finally:
        checks.close()

    big = tmp_path / "big" / "C_M1_T1_01.mcap"  # a source that takes a while to hash
    big.parent.mkdir()
    with open(big, "wb") as f:
        f.truncate(512 << 20)
    slow = [dataclasses.replace(jobs[0], source=big), jobs[1]]
    checks = RunChecks(slow)
    checks.close()  # stops within a block of the first source
    for job in slow:
        with pytest.raises(CancelledError):
            checks.wait(job)


@pytest.mark.parametrize("damage", ["changed", "cut short"])
def test_on_a_process_pool_a_changed_source_is_refused_and_none_of_it_kept(
    sessions: Path, tmp_path: Path, damage: str
) -> None:
    copy = tmp_path / "sessions"
    shutil.copytree(sessions, copy)
    manifest = fx.write_manifest(copy, ASSIGNMENT, tmp_path / "manifest.json")
    source = copy / "L2_M1_T1_01.mcap"
    data = source.read_bytes()
    source.write_bytes(data + b"\0" if damage == "changed" else data[: len(data) // 2])
    out = tmp_path / "out"
    # Cut short, the worker's own read fails too (in the worker, whose warnings stay there):
    # the changed source is still what the run reports.
    with pytest.raises(SourceChangedError, match=r"^clip L2_M1_T1_01: .*L2_M1_T1_01\.mcap"):
        curate_dataset(manifest, out, PARAMS, workers=2)
    assert not list(out.rglob("shard-*.parquet"))
    work = out / WORK_DIR
    assert not (work / "L2_M1_T1_01.arrow").exists()
    assert not list(out.rglob("*.tmp"))  # nothing pending is left to be trusted


def test_a_frame_that_is_no_compressed_image_is_refused_naming_file_and_frame(
    sessions: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    read = SessionReader.iter_raw

    def garbled(self: SessionReader, wanted: list[str] | None = None) -> Iterator[RawMessage]:
        for i, raw in enumerate(read(self, wanted)):
            yield raw._replace(data=b"\xff\xff") if i == 3 else raw

    monkeypatch.setattr(SessionReader, "iter_raw", garbled)
    with pytest.raises(
        CurationError, match=r"C_M1_T1_02\.mcap: frame 3: not a foxglove\.CompressedImage"
    ):
        curate_clip(sessions / "C_M1_T1_02.mcap", PARAMS, Trim())


def test_no_crop_keeps_the_recorded_png_bytes(sessions: Path) -> None:
    path = sessions / "C_M1_T1_02.mcap"
    result = curate_clip(path, CurationParameters(no_crop=True, size=None), Trim(head_frames=2))
    with SessionReader(path) as reader:
        recorded = reader.read_arrays(images=True).camera.images
    images = [r["bytes"] for r in result.table.column("image").to_pylist()]
    assert images == recorded[2:]
    assert result.summary.image_size == fx.SIZE


def test_hold_takes_the_latest_sample_and_differs_from_interp(sessions: Path) -> None:
    path = sessions / "C_M1_T1_01.mcap"
    hold = curate_clip(path, CurationParameters(method="hold", size=16), Trim())
    interp = curate_clip(path, CurationParameters(size=16), Trim())
    fh = np.stack(hold.table.column("force").to_numpy(zero_copy_only=False))
    fi = np.stack(interp.table.column("force").to_numpy(zero_copy_only=False))
    assert not np.allclose(fh, fi)
    with SessionReader(path) as reader:
        force = reader.read_arrays(images=False).force
    # Every held value is one of the recorded samples (no filtering, no interpolation).
    recorded = {tuple(np.float32(v)) for v in force.force_n}
    assert all(tuple(v) in recorded for v in fh[1:])


def test_gaps_and_uncovered_frames_are_flagged(sessions: Path) -> None:
    path = sessions / "C_M1_T1_01.mcap"
    with SessionReader(path) as reader:
        info = reader.info
        arrays = reader.read_arrays(images=False)
    f = arrays.force
    t = (f.log_time_ns - info.start_time_ns) / 1e9
    keep = (t > 0.5) & ((t < 1.5) | (t > 2.0))  # starts late, and a 0.5 s gap
    cut = dataclasses.replace(
        f,
        **{
            k: getattr(f, k)[keep]
            for k in (
                "log_time_ns",
                "device_time_s",
                "force_n",
                "torque_nm",
                "rdt_sequence",
                "ft_sequence",
                "status",
            )
        },
    )
    aligned = align_clip(dataclasses.replace(arrays, force=cut), info, CurationParameters())
    ft = aligned.frame_host_s
    gap = (aligned.flags & QualityFlag.FORCE_GAP) != 0
    uncovered = (aligned.flags & QualityFlag.FORCE_UNCOVERED) != 0
    assert np.all(uncovered[ft < 0.45]) and not np.any(uncovered[ft > 0.6])
    assert np.all(gap[(ft > 1.55) & (ft < 1.95)]) and not np.any(gap[(ft > 0.6) & (ft < 1.4)])
    assert not np.any(aligned.flags & QualityFlag.PSM_GAP)
    stats = RunningStats.of(aligned.force)
    assert np.all(np.isfinite(stats.mean))


def test_sensor_error_samples_are_not_used_and_absent_fields_are_zero(sessions: Path) -> None:
    path = sessions / "C_M1_T1_01.mcap"
    with SessionReader(path) as reader:
        info = reader.info
        arrays = reader.read_arrays(images=False)
    f = arrays.force
    t = (f.log_time_ns - info.start_time_ns) / 1e9
    status = np.where((t > 1.0) & (t < 1.4), 1 << 31, 0).astype(np.int64)
    force_n = np.where(((t > 1.0) & (t < 1.4))[:, None], 1e6, f.force_n)  # garbage when in error
    setpoint = dataclasses.replace(
        arrays.setpoint_js, effort=np.full_like(arrays.setpoint_js.effort, np.nan)
    )
    bad = dataclasses.replace(
        arrays,
        force=dataclasses.replace(f, status=status, force_n=force_n),
        setpoint_js=setpoint,
    )
    aligned = align_clip(bad, info, CurationParameters())
    ft = aligned.frame_host_s
    assert np.abs(aligned.force).max() < 100.0
    assert np.all(aligned.flags[(ft > 1.1) & (ft < 1.3)] & QualityFlag.FORCE_GAP)
    clean = align_clip(arrays, info, CurationParameters())
    psm_bits = QualityFlag.PSM_UNCOVERED | QualityFlag.PSM_GAP
    assert np.array_equal(aligned.flags & psm_bits, clean.flags & psm_bits)  # no new PSM flags
    assert np.all(aligned.state[:, 41:47] == 0.0)  # tq1d..tq6d: never sent
