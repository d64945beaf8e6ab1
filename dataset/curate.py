"""``acq curate``: sessions + manifest → a dataset (contract 4).

Curating one clip is the pure function ``curate_clip(session, parameters, trim)`` → rows and
per-clip statistics (``dataset.align`` reads the clip's streams at its camera frames).
``curate_dataset`` runs it for every clip of the manifest (``dataset.jobs``) on an executor
(``dataset.executor``: inline for one worker, a local process pool by default, or any
``concurrent.futures`` executor, e.g. a cluster's), caches each clip's result under ``OUT/.work/``
(so an interrupted run resumes where it stopped), then cuts the rows into shards per split,
merges the training statistics in manifest order and writes ``info.json`` and a copy of the
manifest. ``.work/`` is removed at the end.
"""

from __future__ import annotations

import dataclasses
import shutil
import statistics
import warnings
from collections.abc import Callable
from concurrent.futures import CancelledError, Executor
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pyarrow as pa

from dataset import columns as cols
from dataset.align import align_clip
from dataset.card import write_dataset_card
from dataset.errors import CurationError, DatasetError, OutputExistsError
from dataset.executor import ClipProgress, JobBackend, run_jobs, uses_local_pool
from dataset.images import ImagePlan, process_frame
from dataset.jobs import (
    CACHE_SUFFIX,
    WORK_DIR,
    ClipJob,
    ClipSummary,
    RunChecks,
    check_session,
    commit_cached,
    load_cached,
    plan_jobs,
    read_cached_rows,
    resolve_sessions_root,
    source_checked,
    store_cached,
)
from dataset.shards import SplitShardWriter, shard_schema
from dataset.stats import RunningStats, merge_all
from dataset.verify import verify_dataset
from schemas import topics
from schemas.dataset import (
    DATA_DIR,
    INFO_FILE,
    MANIFEST_FILE,
    CurationParameters,
    DatasetInfo,
    ShardInfo,
    SourceInfo,
    SplitSummary,
    load_dataset_info,
)
from schemas.errors import SchemaError
from schemas.features import FORCE_LABELS, N_STATE, TORQUE_NAMES
from schemas.files import TEMP_SUFFIX, write_bytes_atomic
from schemas.manifest import Split, SplitManifest, Trim, load_manifest
from schemas.session import CropBox, SessionInfo
from schemas.version import software_version
from sessions.decode import image_payload
from sessions.errors import SessionDamagedError
from sessions.reader import SessionReader

I64 = npt.NDArray[np.int64]

#: Frames between two progress reports of one clip.
_PROGRESS_EVERY = 64
#: The statistics ``info.json`` carries, with their widths.
STAT_COLUMNS: dict[str, int] = {"state": N_STATE, "force": len(FORCE_LABELS), "torque": 3}


# -- one clip ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class ClipResult:
    """A curated clip: its rows (a table of ``shard_schema()``) and summary."""

    table: pa.Table
    summary: ClipSummary


def image_plan(
    params: CurationParameters, info: SessionInfo, frame_w: int, frame_h: int
) -> ImagePlan:
    """The crop box and size of a clip's frames under ``params``."""
    crop: CropBox | None = None
    if not params.no_crop:
        crop = params.crop if params.crop is not None else info.rig.tissue_crop_box
        if crop.x == 0 and crop.y == 0 and (crop.width, crop.height) == (frame_w, frame_h):
            crop = None
    size = None if params.size is None else (params.size, params.size)
    if size is not None and crop is None and size == (frame_w, frame_h):
        size = None
    return ImagePlan(crop=crop, size=size)


def curate_clip(
    session: Path,
    params: CurationParameters,
    trim: Trim,
    progress: ClipProgress | None = None,
    camera_latency_s: float | None = None,
    salvage: bool = False,
    check_info: Callable[[SessionInfo], None] | None = None,
) -> ClipResult:
    """Curate one clip: its rows (one per kept camera frame) and per-clip statistics.

    ``check_info`` sees the session's own metadata before any stream is read (it raises to
    refuse the file). A damaged source (a skipped chunk, a failed checksum) is refused unless
    ``salvage``; then its intact chunks are curated and the summary's ``salvaged`` says what
    was lost.
    """
    try:
        return _curate_clip(session, params, trim, progress, camera_latency_s, salvage, check_info)
    except SessionDamagedError as exc:
        raise CurationError(
            f"{exc}; refusing a damaged source (acq curate --salvage curates its intact "
            "chunks and records what was lost in info.json)"
        ) from exc


def _curate_clip(
    session: Path,
    params: CurationParameters,
    trim: Trim,
    progress: ClipProgress | None,
    camera_latency_s: float | None,
    salvage: bool,
    check_info: Callable[[SessionInfo], None] | None,
) -> ClipResult:
    with warnings.catch_warnings():
        if salvage:  # what was lost goes into the summary, not onto stderr
            warnings.simplefilter("ignore")
        reader = SessionReader(session, strict=not salvage)
    with reader, warnings.catch_warnings():
        if salvage:
            warnings.simplefilter("ignore")
        info = reader.info
        if check_info is not None:
            check_info(info)
        arrays = reader.read_arrays(images=False, contact=False)
        aligned = align_clip(arrays, info, params, camera_latency_s)
        cam = arrays.camera
        n = cam.log_time_ns.size
        keep = np.arange(trim.head_frames, max(trim.head_frames, n - trim.tail_frames))
        name = info.clip.name
        widths = cam.width[cam.width > 0]
        heights = cam.height[cam.height > 0]
        frame_w = int(widths[0]) if widths.size else info.rig.image_width
        frame_h = int(heights[0]) if heights.size else info.rig.image_height
        plan = image_plan(params, info, frame_w, frame_h)
        images = _process_images(reader, cam.log_time_ns, keep, plan, name, progress)
        salvaged = reader.damage_summary() if reader.damaged else ""
    idx = keep
    rows = int(idx.size)
    state = aligned.state[idx]
    force = aligned.force[idx]
    torque = aligned.torque[idx]
    frame_index = cam.frame_index[idx]
    image_col = pa.StructArray.from_arrays(
        [
            cols.binary(images),
            cols.strings([f"{name}_{int(i):06d}.png" for i in frame_index]),
        ],
        fields=list(shard_schema().field("image").type),
    )
    clip = info.clip
    columns = {
        "clip": cols.repeated(name, rows),
        "condition": cols.repeated(str(clip.condition), rows),
        "configuration": cols.repeated(str(clip.configuration), rows),
        "material": cols.repeated(str(clip.material), rows),
        "tool": cols.repeated(str(clip.tool), rows),
        "frame_index": cols.numeric(frame_index, np.int32),
        "timestamp": cols.numeric(aligned.frame_host_s[idx], np.float64),
        "image": image_col,
        "state": cols.fixed_list(state, N_STATE),
        "force": cols.fixed_list(force, len(FORCE_LABELS)),
        "torque": cols.fixed_list(torque, len(TORQUE_NAMES)),
        "jacobian": cols.fixed_list(aligned.jacobian[idx], 36),
        "flags": cols.numeric(aligned.flags[idx], np.int32),
    }
    table = pa.Table.from_arrays(list(columns.values()), schema=shard_schema())
    summary = ClipSummary(
        clip=name,
        rows=rows,
        stats={
            "state": RunningStats.of(state),
            "force": RunningStats.of(force),
            "torque": RunningStats.of(torque),
        },
        clock_fit=aligned.clock_fit,
        crop_box=plan.crop,
        fps=aligned.fps,
        image_size=plan.output_size(frame_w, frame_h),
        salvaged=salvaged,
    )
    return ClipResult(table=table, summary=summary)


def _process_images(
    reader: SessionReader,
    frame_log_ns: I64,
    keep: npt.NDArray[np.intp],
    plan: ImagePlan,
    clip: str,
    progress: ClipProgress | None,
) -> list[bytes]:
    """The curated PNG of every kept frame, streaming the camera topic (bounded memory)."""
    wanted = np.zeros(frame_log_ns.size, dtype=bool)
    wanted[keep] = True
    out: list[bytes] = []
    total = int(keep.size)
    for i, raw in enumerate(reader.iter_raw([topics.CAMERA_IMAGE])):
        if i >= frame_log_ns.size or raw.log_time_ns != frame_log_ns[i]:
            raise CurationError(
                f"{reader.path}: camera frame {i} changed between two reads of the file"
            )
        if not wanted[i]:
            continue
        where = f"{reader.path}: frame {i}"
        try:
            frame = image_payload(raw.data)
        except Exception as exc:  # protobuf's DecodeError derives from Exception
            raise CurationError(f"{where}: not a foxglove.CompressedImage ({exc})") from exc
        out.append(process_frame(frame.data, frame.format, plan, where))
        if progress is not None and (len(out) % _PROGRESS_EVERY == 0 or len(out) == total):
            progress(clip, len(out), total)
    if len(out) != total:
        raise CurationError(f"{reader.path}: {total - len(out)} camera frames could not be read")
    return out


# -- the run ---------------------------------------------------------------------------------


def run_job(job: ClipJob, progress: ClipProgress | None = None) -> ClipSummary:
    """The executor's task: check the source, reuse the cached clip or curate it (its own
    session metadata checked against the manifest entry) and cache it.

    The source's hash is checked beside curating it (``source_checked``), and always before
    anything is cached or returned; unless the run checks it (``checked_by_run``), when the
    rows are left pending for the run to commit.
    """
    if job.checked_by_run:
        cached = load_cached(job)
        if cached is not None:
            return cached
        result = _curate_job(job, progress)
    else:
        with source_checked(job) as check:
            cached = load_cached(job)
            if cached is not None:
                check.result()
                return cached
            result = _curate_job(job, progress)
            check.result()
    store_cached(job, result.table, result.summary)
    return result.summary


def _curate_job(job: ClipJob, progress: ClipProgress | None) -> ClipResult:
    return curate_clip(
        job.source,
        job.params,
        job.trim,
        progress,
        job.camera_latency_s,
        job.salvage,
        check_info=partial(check_session, job),
    )


@dataclass(frozen=True)
class CurationEvent:
    """Progress of a run: ``kind`` is ``start``, ``clip``, ``frames``, ``shards``, ``done``, or
    ``complete`` (the output already held this very dataset: nothing was done)."""

    kind: str
    clip: str = ""
    done: int = 0
    total: int = 0
    detail: str = ""


EventSink = Callable[[CurationEvent], None]


def _execute(
    jobs: list[ClipJob], workers: int, executor: Executor | JobBackend | None, emit: EventSink
) -> dict[str, ClipSummary]:
    """Run every job; a local pool's sources are checked by this process (``RunChecks``),
    every other run's beside each task."""
    summaries: dict[str, ClipSummary] = {}
    checks = RunChecks(jobs) if uses_local_pool(workers, executor) else None
    if checks is not None:
        jobs = [dataclasses.replace(j, checked_by_run=True) for j in jobs]

    def on_frames(clip: str, done: int, total: int) -> None:
        failure = None if checks is None else checks.first_failure()
        if failure is not None:  # stop now, not when the clip's task ends
            raise failure
        emit(CurationEvent("frames", clip=clip, done=done, total=total))

    def finished(job: ClipJob, s: ClipSummary) -> None:
        if checks is not None:
            checks.wait(job)
            if not s.cached:
                commit_cached(job)
        summaries[job.clip] = s
        emit(CurationEvent("clip", clip=job.clip, done=s.rows, detail=_clip_detail(s)))

    def failed(job: ClipJob, exc: BaseException) -> None:
        # As beside a task: a changed source is the error, whatever reading it did.
        if checks is None:
            return
        try:
            checks.wait(job)
        except CancelledError:
            return
        except BaseException as source_error:
            raise source_error from exc

    try:
        run_jobs(
            run_job, jobs, on_frames, finished, failed=failed, workers=workers, executor=executor
        )
    finally:
        if checks is not None:
            checks.close()
    return summaries


def _clip_detail(s: ClipSummary) -> str:
    parts = [f"{s.rows} rows"]
    for device, fit in sorted(s.clock_fit.items()):
        if "drift_ppm" in fit:
            parts.append(f"{device} drift {fit['drift_ppm']:+.1f} ppm")
        else:
            parts.append(f"{device} on receive times")
    if s.salvaged:
        parts.append(f"SALVAGED: {s.salvaged}")
    if s.cached:
        parts.append("cached")
    return ", ".join(parts)


def _clear_stale(split_dir: Path, keep: set[str]) -> None:
    if not split_dir.is_dir():
        return
    for p in split_dir.iterdir():
        if (p.name.startswith(".shard-") and p.name.endswith(".tmp")) or (
            p.name.startswith("shard-") and p.name.endswith(".parquet") and p.name not in keep
        ):
            p.unlink()


def curate_dataset(
    manifest_path: Path,
    out_dir: Path,
    params: CurationParameters,
    *,
    sessions_root: Path | None = None,
    workers: int = 1,
    executor: Executor | JobBackend | None = None,
    on_event: EventSink | None = None,
    camera_latency_s: float | None = None,
    salvage: bool = False,
) -> DatasetInfo:
    """Build contract 4's dataset under ``out_dir`` from a manifest; returns its info.

    A damaged source is refused unless ``salvage``: then its intact chunks are curated and its
    ``info.json`` source entry says what was lost (``salvaged``).

    Resumes an interrupted run into the same ``out_dir`` (its ``.work/`` cache). An ``out_dir``
    that already holds a finished dataset is left as it is: if that dataset is intact and was
    curated from this manifest with these parameters, its info is returned (event
    ``complete``), else ``OutputExistsError`` says why not. A run that fails keeps the clips it
    finished under ``.work/`` for the next run, and its error says so.
    """
    emit: EventSink = on_event or (lambda _e: None)
    try:
        manifest = load_manifest(manifest_path)
    except SchemaError as exc:
        raise CurationError(str(exc)) from exc
    root = (
        sessions_root
        if sessions_root is not None
        else resolve_sessions_root(manifest, manifest_path)
    )
    out_dir = Path(out_dir)
    work_dir = out_dir / WORK_DIR
    if (out_dir / INFO_FILE).exists() and not work_dir.exists():
        done = _finished_dataset(out_dir, manifest_path, params)
        emit(CurationEvent("complete", detail=f"complete: {done.reason}; nothing to do"))
        return done.info
    jobs = plan_jobs(manifest, root, params, work_dir, camera_latency_s)
    if salvage:
        jobs = [dataclasses.replace(j, salvage=True) for j in jobs]
    if not jobs:
        raise CurationError(f"{manifest_path}: the manifest lists no clips")
    work_dir.mkdir(parents=True, exist_ok=True)
    _remove_strays(work_dir)  # an earlier run's worker killed mid-write
    emit(CurationEvent("start", total=len(jobs)))
    try:
        info = _build(manifest, manifest_path, out_dir, params, jobs, workers, executor, emit)
    except DatasetError as exc:
        _note_work_kept(exc, work_dir)
        raise
    shutil.rmtree(work_dir)
    emit(CurationEvent("done", done=sum(s.rows for s in info.splits.values()), total=len(jobs)))
    return info


@dataclass(frozen=True)
class _Finished:
    info: DatasetInfo
    reason: str


def _finished_dataset(out_dir: Path, manifest_path: Path, params: CurationParameters) -> _Finished:
    """The finished dataset at ``out_dir`` if it is intact and is this manifest's under these
    parameters; else ``OutputExistsError`` with the first reason it is not."""

    def refuse(why: str) -> OutputExistsError:
        return OutputExistsError(
            f"{out_dir}: already holds a dataset ({INFO_FILE}) that {why}; "
            "curate into a new directory"
        )

    try:
        info = load_dataset_info(out_dir / INFO_FILE)
    except SchemaError as exc:
        raise refuse(f"cannot be read ({exc})") from exc
    copy = out_dir / MANIFEST_FILE
    if not copy.is_file() or copy.read_bytes() != manifest_path.read_bytes():
        raise refuse(f"was curated from another manifest than {manifest_path}")
    if info.parameters != params:
        raise refuse("was curated with other parameters")
    report = verify_dataset(out_dir, hash_files=True)
    if not report.ok:
        raise refuse(f"is damaged ({report.problems[0]})")
    return _Finished(
        info, f"{report.shards_checked} intact shards of {manifest_path}, same parameters"
    )


def _remove_strays(work_dir: Path) -> None:
    """Remove the temporaries of cache files that were never finished under ``work_dir``."""
    if work_dir.is_dir():
        for stray in work_dir.glob(f".*{TEMP_SUFFIX}"):
            stray.unlink(missing_ok=True)


def _note_work_kept(exc: DatasetError, work_dir: Path) -> None:
    """Say in ``exc`` that the clips curated so far wait under ``work_dir`` (or remove
    ``work_dir`` when it holds none). A worker killed mid-write (a cancelled cluster task,
    say) can leave a cache file's temporary behind: those go, whole cache files stay."""
    _remove_strays(work_dir)
    if work_dir.is_dir() and not any(work_dir.glob(f"*{CACHE_SUFFIX}")):
        shutil.rmtree(work_dir, ignore_errors=True)
        return
    if exc.args and isinstance(exc.args[0], str):
        exc.args = (
            f"{exc.args[0]} (the clips curated so far are kept in {work_dir}: a rerun "
            "resumes from them; delete it to start afresh)",
            *exc.args[1:],
        )


def _build(
    manifest: SplitManifest,
    manifest_path: Path,
    out_dir: Path,
    params: CurationParameters,
    jobs: list[ClipJob],
    workers: int,
    executor: Executor | JobBackend | None,
    emit: EventSink,
) -> DatasetInfo:
    """Curate every job, then write the shards, the manifest copy and ``info.json``."""
    summaries = _execute(jobs, workers, executor, emit)

    shards: list[ShardInfo] = []
    splits: dict[Split, SplitSummary] = {}
    for split in Split:
        split_jobs = [j for j in jobs if j.split is split]
        if split not in manifest.splits:
            continue
        emit(CurationEvent("shards", detail=split.value, total=len(split_jobs)))
        writer = SplitShardWriter(out_dir, split, params.max_shard_rows, params.max_shard_bytes)
        for job in split_jobs:
            table = read_cached_rows(job)
            writer.add(job.clip, table)
        written = writer.close()
        _clear_stale(out_dir / DATA_DIR / split.value, {Path(s.path).name for s in written})
        shards.extend(written)
        splits[split] = SplitSummary(
            rows=sum(summaries[j.clip].rows for j in split_jobs),
            clips=[j.clip for j in split_jobs],
        )

    train = [summaries[j.clip] for j in jobs if j.split is Split.TRAIN]
    stats = {
        key: merge_all([s.stats[key] for s in train], width).to_feature_stats()
        for key, width in STAT_COLUMNS.items()
    }
    all_s = [summaries[j.clip] for j in jobs]
    sizes = sorted({s.image_size for s in all_s})
    info = DatasetInfo(
        software_version=software_version(),
        # statistics, not numpy: np.median imports numpy.ma (20 ms) for a handful of values.
        fps=round(float(statistics.median(s.fps for s in all_s)), 3),
        image_size=sizes[0] if len(sizes) == 1 else None,
        splits=splits,
        shards=shards,
        stats=stats,
        sources=[
            SourceInfo(
                clip=j.clip,
                split=j.split,
                path=j.relative_path,
                sha256=j.sha256,
                rows=summaries[j.clip].rows,
                crop_box=summaries[j.clip].crop_box,
                clock_fit=summaries[j.clip].clock_fit,
                salvaged=summaries[j.clip].salvaged or None,
            )
            for j in jobs
        ],
        parameters=params,
        trims={
            s: (manifest.trim(s).head_frames, manifest.trim(s).tail_frames) for s in manifest.splits
        },
    )
    write_bytes_atomic(out_dir / MANIFEST_FILE, manifest_path.read_bytes())
    write_dataset_card(out_dir, info, manifest)
    write_bytes_atomic(out_dir / INFO_FILE, (info.model_dump_json(indent=2) + "\n").encode())
    return info
