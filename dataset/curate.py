"""``acq curate``: sessions + manifest → a dataset (contract 4).

Curating one clip is the pure function ``curate_clip(session, parameters, trim)`` → rows and
per-clip statistics. ``curate_dataset`` runs it for every clip of the manifest on an executor
(inline for one worker, a local process pool by default, or any ``concurrent.futures``
executor, e.g. a cluster's), caches each clip's result under ``OUT/.work/`` (so an interrupted
run resumes where it stopped), then cuts the rows into shards per split, merges the training
statistics in manifest order and writes ``info.json`` and a copy of the manifest. ``.work/`` is
removed at the end.
"""

from __future__ import annotations

import hashlib
import json
import os
import queue
import shutil
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Executor, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
import pyarrow as pa
import pyarrow.parquet as pq

from dataset.align import ClockFit, ClockFitError, fit_clock, refine_offset_s
from dataset.errors import DatasetError
from dataset.features import assemble_state, flatten_jacobian, joints_with_jaw
from dataset.images import ImagePlan, process_frame
from dataset.reader import SessionArrays, SessionReader, decode_image
from dataset.resample import Method, Resampled, default_cutoff_hz, median_period_s, resample
from dataset.shards import (
    DATA_DIR,
    INFO_FILE,
    MANIFEST_FILE,
    SplitShardWriter,
    shard_schema,
    write_table_atomic,
)
from dataset.stats import RunningStats, merge_all
from schemas import topics
from schemas.dataset import (
    CurationParameters,
    DatasetInfo,
    QualityFlag,
    ShardInfo,
    SourceInfo,
    SplitSummary,
)
from schemas.features import FORCE_LABELS, N_STATE, TORQUE_NAMES
from schemas.manifest import Split, SplitManifest, Trim, load_manifest
from schemas.session import CropBox, SessionInfo

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]

#: Where per-clip results wait until the shards are written.
WORK_DIR = ".work"
#: The schema-metadata key of a cached clip result.
_CACHE_KEY = b"forcekit_clip"
#: Frames between two progress reports of one clip.
_PROGRESS_EVERY = 64
#: The ATI status word's error bit: samples carrying it are not used.
ATI_ERROR_BIT = 1 << 31
#: Least correlation between sensor and robot force for ``--refine-offset`` to move the clock.
MIN_REFINE_CORRELATION = 0.9
#: The statistics ``info.json`` carries, with their widths.
STAT_COLUMNS: dict[str, int] = {"state": N_STATE, "force": len(FORCE_LABELS), "torque": 3}


class CurationError(DatasetError):
    """Curation cannot proceed (bad output directory, a clip that yields nothing usable)."""


class SourceChangedError(CurationError):
    """A source session's bytes differ from the manifest's sha256."""


class OutputExistsError(CurationError, FileExistsError):
    """The output directory already holds a finished dataset."""


# -- one clip ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class ClipSummary:
    """Everything of a curated clip but its rows (small, crosses process boundaries)."""

    clip: str
    rows: int
    stats: dict[str, RunningStats]
    clock_fit: dict[str, dict[str, float]]
    crop_box: CropBox | None
    fps: float
    image_size: tuple[int, int]
    cached: bool = False

    def to_json(self) -> str:
        return json.dumps(
            {
                "clip": self.clip,
                "rows": self.rows,
                "stats": {k: v.to_feature_stats().model_dump() for k, v in self.stats.items()},
                "clock_fit": self.clock_fit,
                "crop_box": None if self.crop_box is None else self.crop_box.model_dump(),
                "fps": self.fps,
                "image_size": list(self.image_size),
            }
        )

    @classmethod
    def from_json(cls, text: str) -> ClipSummary:
        from schemas.dataset import FeatureStats

        raw = json.loads(text)
        return cls(
            clip=raw["clip"],
            rows=int(raw["rows"]),
            stats={
                k: RunningStats.from_feature_stats(FeatureStats.model_validate(v))
                for k, v in raw["stats"].items()
            },
            clock_fit=raw["clock_fit"],
            crop_box=None if raw["crop_box"] is None else CropBox.model_validate(raw["crop_box"]),
            fps=float(raw["fps"]),
            image_size=(int(raw["image_size"][0]), int(raw["image_size"][1])),
            cached=True,
        )


@dataclass(frozen=True)
class ClipResult:
    """A curated clip: its rows (a table of ``shard_schema()``) and summary."""

    table: pa.Table
    summary: ClipSummary


#: Called as ``progress(clip, frames_done, frames_total)``.
ClipProgress = Callable[[str, int, int], None]


@dataclass(frozen=True)
class StreamTimes:
    """One stream's sample instants on the host clock (s since the session start)."""

    host_s: F64
    source: Literal["device", "receive"]


def _receive_s(log_time_ns: I64, start_ns: int) -> F64:
    return np.asarray((log_time_ns - start_ns) / 1e9, dtype=np.float64)


def _fit_device(
    device: str, device_time_s: F64, log_time_ns: I64, start_ns: int
) -> ClockFit | None:
    # Samples without a device time (an imported bag's zero stamps) are left out of the fit;
    # a stream with none at all is timed by its receive times.
    if not np.any(np.isfinite(device_time_s)):
        return None
    try:
        return fit_clock(device, device_time_s, _receive_s(log_time_ns, start_ns))
    except ClockFitError:
        return None


def _times(
    fit: ClockFit | None, device_time_s: F64, log_time_ns: I64, start_ns: int
) -> StreamTimes:
    """Mapped device times where the stream has any (NaN for a sample without one: curation
    leaves it out), else receive times."""
    if fit is not None and np.any(np.isfinite(device_time_s)):
        return StreamTimes(fit.to_host_s(device_time_s), "device")
    return StreamTimes(_receive_s(log_time_ns, start_ns), "receive")


@dataclass(frozen=True)
class AlignedClip:
    """A clip's streams read at each camera frame (all frames, before trimming)."""

    frame_host_s: F64
    state: npt.NDArray[np.float32]
    force: npt.NDArray[np.float32]
    torque: npt.NDArray[np.float32]
    jacobian: npt.NDArray[np.float32]
    flags: npt.NDArray[np.int32]
    clock_fit: dict[str, dict[str, float]]
    fps: float


def align_clip(
    arrays: SessionArrays,
    info: SessionInfo,
    params: CurationParameters,
    camera_latency_s: float | None = None,
) -> AlignedClip:
    """Fit the clocks, then resample every stream at the camera frames' host instants.

    Each device's known constant latency (``SessionInfo.latency_s``, e.g. the camera's exposure
    and read-out before transfer, measured once per rig) is subtracted from its mapped times:
    no receive-time fit can tell a constant delay from a clock offset. ``camera_latency_s``
    overrides the session's value for the camera.
    """
    start_ns = info.start_time_ns
    cam = arrays.camera
    latency = {d: float(info.latency_s.get(d, 0.0)) for d in ("force_sensor", "psm", "camera")}
    if camera_latency_s is not None:
        latency["camera"] = camera_latency_s
    raw_fits: dict[str, ClockFit | None] = {
        "force_sensor": _fit_device(
            "force_sensor", arrays.force.device_time_s, arrays.force.log_time_ns, start_ns
        ),
        "psm": _fit_device(
            "psm", arrays.measured_js.device_time_s, arrays.measured_js.log_time_ns, start_ns
        ),
        "camera": _fit_device("camera", cam.device_time_s, cam.log_time_ns, start_ns),
    }
    fits = {d: None if f is None else f.shifted(-latency[d]) for d, f in raw_fits.items()}
    cam_fit = fits["camera"]
    if cam_fit is not None:
        frame_t = cam_fit.to_host_s(cam.device_time_s)
        # A frame without a device time is placed by its receive time.
        receive_t = _receive_s(cam.log_time_ns, start_ns) - latency["camera"]
        frame_t = np.where(np.isfinite(frame_t), frame_t, receive_t)
    else:
        frame_t = _receive_s(cam.log_time_ns, start_ns) - latency["camera"]
    fps = 1.0 / median_period_s(np.sort(frame_t)) if frame_t.size > 1 else 30.0
    method = Method(params.method)
    cutoff = params.cutoff_hz if params.cutoff_hz is not None else default_cutoff_hz(fps)

    def at(
        fit: ClockFit | None,
        arr_times: tuple[F64, I64],
        values: F64,
        valid: npt.NDArray[np.bool_] | None = None,
        *,
        quaternion: bool = False,
    ) -> Resampled:
        t = _times(fit, arr_times[0], arr_times[1], start_ns).host_s
        v = np.array(values, dtype=np.float64).reshape(t.size, -1)
        v[:, ~np.any(np.isfinite(v), axis=0)] = 0.0  # a field the source never sends
        keep = np.all(np.isfinite(v), axis=1) & np.isfinite(t)
        if valid is not None:
            keep &= valid
        return resample(
            t[keep], v[keep], frame_t, method=method, cutoff_hz=cutoff, quaternion=quaternion
        )

    force_fit = fits["force_sensor"]
    psm_fit = fits["psm"]
    summary = {
        d: {**(f.summary() if f is not None else {}), "latency_s": latency[d]}
        for d, f in fits.items()
    }
    f, pw = arrays.force, arrays.psm_wrench
    if params.refine_force_offset and force_fit is not None:
        ft = _times(force_fit, f.device_time_s, f.log_time_ns, start_ns).host_s
        pt = _times(psm_fit, pw.device_time_s, pw.log_time_ns, start_ns).host_s
        fok, pok = np.isfinite(ft), np.isfinite(pt)
        shift, corr = refine_offset_s(ft[fok], f.force_n[fok], pt[pok], pw.force_n[pok])
        if corr < MIN_REFINE_CORRELATION:
            shift = 0.0  # the robot's estimate does not follow the sensor well enough to trust
        force_fit = force_fit.shifted(shift)
        summary["force_sensor"] = {
            **summary["force_sensor"],
            **force_fit.summary(),
            "refined_shift_s": shift,
            "refine_correlation": corr,
        }

    sensor_ok = (f.status < 0) | ((f.status & ATI_ERROR_BIT) == 0)  # -1: no status word
    force = at(force_fit, (f.device_time_s, f.log_time_ns), f.force_n, sensor_ok)
    torque = at(force_fit, (f.device_time_s, f.log_time_ns), f.torque_nm, sensor_ok)

    def joints(name: str) -> tuple[Resampled, Resampled, Resampled]:
        js = getattr(arrays, name)
        tt = (js.device_time_s, js.log_time_ns)
        return (
            at(psm_fit, tt, _width(js.position, 6 if "jaw" not in name else 1), js.valid),
            at(psm_fit, tt, _width(js.velocity, 6 if "jaw" not in name else 1), js.valid),
            at(psm_fit, tt, _width(js.effort, 6 if "jaw" not in name else 1), js.valid),
        )

    mq, mv, me = joints("measured_js")
    sq, _sv, se = joints("setpoint_js")
    jq, jv, je = joints("jaw_measured_js")
    jsq, _jsv, jse = joints("jaw_setpoint_js")
    pose = arrays.pose
    ptimes = (pose.device_time_s, pose.log_time_ns)
    pos = at(psm_fit, ptimes, pose.position_m, pose.valid)
    quat = at(psm_fit, ptimes, pose.orientation_xyzw, pose.valid, quaternion=True)
    tw = arrays.twist
    ttimes = (tw.device_time_s, tw.log_time_ns)
    lin = at(psm_fit, ttimes, tw.linear_mps, tw.valid)
    ang = at(psm_fit, ttimes, tw.angular_radps, tw.valid)
    wtimes = (pw.device_time_s, pw.log_time_ns)
    psm_f = at(psm_fit, wtimes, pw.force_n)
    psm_t = at(psm_fit, wtimes, pw.torque_nm)
    jac = arrays.jacobian
    jacobian = at(psm_fit, (jac.device_time_s, jac.log_time_ns), jac.data, jac.valid)

    state = assemble_state(
        {
            "position": pos.values,
            "orientation": quat.values,
            "linear_velocity": lin.values,
            "angular_velocity": ang.values,
            "joint_position": joints_with_jaw(mq.values, jq.values),
            "joint_velocity": joints_with_jaw(mv.values, jv.values),
            "joint_effort": joints_with_jaw(me.values, je.values),
            "joint_position_desired": joints_with_jaw(sq.values, jsq.values),
            "joint_effort_desired": joints_with_jaw(se.values, jse.values),
            "psm_force": psm_f.values,
            "psm_torque": psm_t.values,
        },
        clip=info.clip.name,
    )
    psm_parts = [
        mq,
        mv,
        me,
        sq,
        se,
        jq,
        jv,
        je,
        jsq,
        jse,
        pos,
        quat,
        lin,
        ang,
        psm_f,
        psm_t,
        jacobian,
    ]
    flags = np.zeros(frame_t.size, dtype=np.int32)
    flags[force.gap | torque.gap] |= QualityFlag.FORCE_GAP
    flags[force.uncovered | torque.uncovered] |= QualityFlag.FORCE_UNCOVERED
    flags[np.logical_or.reduce([p.gap for p in psm_parts])] |= QualityFlag.PSM_GAP
    flags[np.logical_or.reduce([p.uncovered for p in psm_parts])] |= QualityFlag.PSM_UNCOVERED
    jumps = np.concatenate([[False], np.diff(cam.frame_index) > 1])
    flags[(cam.dropped_before > 0) | jumps] |= QualityFlag.CAMERA_DROP
    jac_values = jacobian.values.reshape(-1, 6, 6)
    return AlignedClip(
        frame_host_s=frame_t,
        state=np.nan_to_num(state),
        force=np.nan_to_num(force.values).astype(np.float32),
        torque=np.nan_to_num(torque.values).astype(np.float32),
        jacobian=np.nan_to_num(flatten_jacobian(jac_values)),
        flags=flags,
        clock_fit=summary,
        fps=float(fps),
    )


def _width(values: F64, width: int) -> F64:
    """Values as (n, width): missing columns (an empty field) become NaN, extras are cut."""
    v = np.asarray(values, dtype=np.float64)
    v = v.reshape(v.shape[0], -1)
    if v.shape[1] >= width:
        return v[:, :width]
    out = np.full((v.shape[0], width), np.nan)
    out[:, : v.shape[1]] = v
    return out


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


def _fixed_list(values: npt.NDArray[Any], width: int) -> pa.Array:
    flat = pa.array(np.ascontiguousarray(values, dtype=np.float32).reshape(-1))
    return pa.FixedSizeListArray.from_arrays(flat, width)


def curate_clip(
    session: Path,
    params: CurationParameters,
    trim: Trim,
    progress: ClipProgress | None = None,
    camera_latency_s: float | None = None,
) -> ClipResult:
    """Curate one clip: its rows (one per kept camera frame) and per-clip statistics."""
    with SessionReader(session) as reader:
        info = reader.info
        arrays = reader.read_arrays(images=False)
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
    idx = keep
    rows = int(idx.size)
    state = aligned.state[idx]
    force = aligned.force[idx]
    torque = aligned.torque[idx]
    frame_index = cam.frame_index[idx]
    image_col = pa.StructArray.from_arrays(
        [
            pa.array(images, type=pa.binary()),
            pa.array([f"{name}_{int(i):06d}.png" for i in frame_index], type=pa.string()),
        ],
        fields=list(shard_schema().field("image").type),
    )
    clip = info.clip
    columns = {
        "clip": pa.array([name] * rows, type=pa.string()),
        "condition": pa.array([str(clip.condition)] * rows, type=pa.string()),
        "configuration": pa.array([str(clip.configuration)] * rows, type=pa.string()),
        "material": pa.array([str(clip.material)] * rows, type=pa.string()),
        "tool": pa.array([str(clip.tool)] * rows, type=pa.string()),
        "frame_index": pa.array(frame_index.astype(np.int32), type=pa.int32()),
        "timestamp": pa.array(aligned.frame_host_s[idx], type=pa.float64()),
        "image": image_col,
        "state": _fixed_list(state, N_STATE),
        "force": _fixed_list(force, len(FORCE_LABELS)),
        "torque": _fixed_list(torque, len(TORQUE_NAMES)),
        "jacobian": _fixed_list(aligned.jacobian[idx], 36),
        "flags": pa.array(aligned.flags[idx], type=pa.int32()),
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
        fmt, data, _stamp = decode_image(raw.data)
        out.append(process_frame(data, fmt, plan, f"{reader.path}: frame {i}"))
        if progress is not None and (len(out) % _PROGRESS_EVERY == 0 or len(out) == total):
            progress(clip, len(out), total)
    if len(out) != total:
        raise CurationError(f"{reader.path}: {total - len(out)} camera frames could not be read")
    return out


# -- the run ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class ClipJob:
    """One clip to curate, as the executor receives it."""

    clip: str
    split: Split
    source: Path
    relative_path: str
    sha256: str
    trim: Trim
    params: CurationParameters
    work_dir: Path
    camera_latency_s: float | None = None

    @property
    def cache_path(self) -> Path:
        return self.work_dir / f"{self.clip}.parquet"

    @property
    def cache_key(self) -> str:
        """What the cached result depends on."""
        return json.dumps(
            {
                "sha256": self.sha256,
                "params": self.params.model_dump(mode="json"),
                "trim": self.trim.model_dump(mode="json"),
                "camera_latency_s": self.camera_latency_s,
            },
            sort_keys=True,
        )


def sha256_file(path: Path) -> str:
    """Hex sha256 of a file's bytes."""
    digest = hashlib.sha256()
    try:
        with open(path, "rb") as f:
            while block := f.read(1 << 22):
                digest.update(block)
    except OSError as exc:
        raise CurationError(f"{path}: cannot read source: {exc.strerror or exc}") from exc
    return digest.hexdigest()


def check_source(job: ClipJob) -> None:
    """Refuse a source whose bytes differ from the manifest's hash."""
    actual = sha256_file(job.source)
    if actual != job.sha256:
        raise SourceChangedError(
            f"clip {job.clip}: {job.source} has sha256 {actual}, the manifest says {job.sha256}; "
            "the source changed since the manifest was built"
        )


def load_cached(job: ClipJob) -> ClipSummary | None:
    """The cached summary of ``job`` if a whole, matching result is under ``.work/``."""
    if not job.cache_path.exists():
        return None
    try:
        meta = pq.read_schema(job.cache_path).metadata or {}
    except (OSError, pa.ArrowInvalid):
        return None
    raw = meta.get(_CACHE_KEY)
    if raw is None:
        return None
    entry = json.loads(raw)
    if entry.get("key") != job.cache_key:
        return None
    return ClipSummary.from_json(entry["summary"])


def run_job(job: ClipJob, progress: Any = None) -> ClipSummary:
    """The executor's task: check the source, reuse or compute the clip, cache it.

    ``progress`` is a ``ClipProgress`` callable or a queue (``put((clip, done, total))``).
    """
    check_source(job)
    cached = load_cached(job)
    if cached is not None:
        return cached
    report: ClipProgress | None = None
    if callable(progress):
        report = progress
    elif progress is not None:
        sink = progress

        def report(clip: str, done: int, total: int) -> None:
            sink.put((clip, done, total))

    result = curate_clip(job.source, job.params, job.trim, report, job.camera_latency_s)
    entry = json.dumps({"key": job.cache_key, "summary": result.summary.to_json()})
    table = result.table.replace_schema_metadata(
        {**(result.table.schema.metadata or {}), _CACHE_KEY: entry.encode()}
    )
    job.cache_path.parent.mkdir(parents=True, exist_ok=True)
    write_table_atomic(table, job.cache_path)
    return result.summary


@dataclass(frozen=True)
class CurationEvent:
    """Progress of a run: ``kind`` is ``start``, ``clip``, ``frames``, ``shards`` or ``done``."""

    kind: str
    clip: str = ""
    done: int = 0
    total: int = 0
    detail: str = ""


EventSink = Callable[[CurationEvent], None]


def resolve_sessions_root(manifest: SplitManifest, manifest_path: Path) -> Path:
    """The manifest's sessions root: as given if it exists, else beside the manifest."""
    root = Path(manifest.sessions_root)
    if root.is_absolute() or root.exists():
        return root
    beside = manifest_path.parent / root
    return beside if beside.exists() else root


def plan_jobs(
    manifest: SplitManifest,
    sessions_root: Path,
    params: CurationParameters,
    work_dir: Path,
    camera_latency_s: float | None = None,
) -> list[ClipJob]:
    """One job per manifest source, in the manifest's split order."""
    from schemas.errors import SchemaError

    jobs = []
    for split, src in manifest.sources():
        try:
            path = src.resolve(sessions_root)
        except SchemaError as exc:
            raise CurationError(str(exc)) from exc
        if not path.is_file():
            raise CurationError(f"clip {src.clip}: source {path} does not exist")
        jobs.append(
            ClipJob(
                clip=src.clip.name,
                split=split,
                source=path,
                relative_path=src.path,
                sha256=src.sha256,
                trim=manifest.trim(split),
                params=params,
                work_dir=work_dir,
                camera_latency_s=camera_latency_s,
            )
        )
    return jobs


def _execute(
    jobs: list[ClipJob], workers: int, executor: Executor | None, emit: EventSink
) -> dict[str, ClipSummary]:
    summaries: dict[str, ClipSummary] = {}

    def on_frames(clip: str, done: int, total: int) -> None:
        emit(CurationEvent("frames", clip=clip, done=done, total=total))

    def finished(job: ClipJob, s: ClipSummary) -> None:
        summaries[job.clip] = s
        emit(CurationEvent("clip", clip=job.clip, done=s.rows, detail=_clip_detail(s)))

    if executor is None and workers <= 1:
        for job in jobs:
            finished(job, run_job(job, on_frames))
        return summaries
    if executor is not None:
        _run_on(executor, jobs, None, on_frames, finished)
        return summaries
    # A fork server started clean (no threads of ours, modules preloaded) forks the workers.
    ctx = get_context("forkserver")
    ctx.set_forkserver_preload([__name__])
    sink = ctx.Queue()
    try:
        with ProcessPoolExecutor(
            workers, mp_context=ctx, initializer=_set_worker_sink, initargs=(sink,)
        ) as pool:
            _run_on(pool, jobs, sink, on_frames, finished)
    finally:
        sink.close()
        sink.join_thread()
    return summaries


#: The progress queue of a pool worker (set by the pool's initializer).
_WORKER_SINK: Any = None


def _set_worker_sink(sink: Any) -> None:
    global _WORKER_SINK  # noqa: PLW0603 (one per worker process, set once)
    _WORKER_SINK = sink


def _pool_job(job: ClipJob) -> ClipSummary:
    return run_job(job, _WORKER_SINK)


def _run_on(
    executor: Executor,
    jobs: list[ClipJob],
    sink: Any,
    on_frames: ClipProgress,
    finished: Callable[[ClipJob, ClipSummary], None],
) -> None:
    task = run_job if sink is None else _pool_job
    pending: dict[Future[ClipSummary], ClipJob] = {executor.submit(task, job): job for job in jobs}
    try:
        while pending:
            done, _ = wait(pending, timeout=0.25, return_when=FIRST_COMPLETED)
            _drain(sink, on_frames)
            for fut in done:
                finished(pending.pop(fut), fut.result())
        _drain(sink, on_frames)
    finally:
        for fut in pending:
            fut.cancel()


def _drain(sink: Any, on_frames: ClipProgress) -> None:
    if sink is None:
        return
    while True:
        try:
            clip, done, total = sink.get_nowait()
        except queue.Empty:
            return
        on_frames(clip, done, total)


def _clip_detail(s: ClipSummary) -> str:
    parts = [f"{s.rows} rows"]
    for device, fit in sorted(s.clock_fit.items()):
        if "drift_ppm" in fit:
            parts.append(f"{device} drift {fit['drift_ppm']:+.1f} ppm")
        else:
            parts.append(f"{device} on receive times")
    if s.cached:
        parts.append("cached")
    return ", ".join(parts)


def _write_bytes_atomic(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def _clear_stale(split_dir: Path, keep: set[str]) -> None:
    if not split_dir.is_dir():
        return
    for p in split_dir.iterdir():
        if (p.name.startswith(".shard-") and p.name.endswith(".tmp")) or (
            p.name.startswith("shard-") and p.name.endswith(".parquet") and p.name not in keep
        ):
            p.unlink()


def _software_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("forcekit")
    except PackageNotFoundError:
        return "0+unknown"


def curate_dataset(
    manifest_path: Path,
    out_dir: Path,
    params: CurationParameters,
    *,
    sessions_root: Path | None = None,
    workers: int = 1,
    executor: Executor | None = None,
    on_event: EventSink | None = None,
    camera_latency_s: float | None = None,
) -> DatasetInfo:
    """Build contract 4's dataset under ``out_dir`` from a manifest; returns its info.

    Resumes an interrupted run into the same ``out_dir`` (its ``.work/`` cache); refuses an
    ``out_dir`` that already holds a finished dataset.
    """
    emit: EventSink = on_event or (lambda _e: None)
    from schemas.errors import SchemaError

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
        raise OutputExistsError(
            f"{out_dir}: already holds a dataset ({INFO_FILE}); curate into a new directory"
        )
    jobs = plan_jobs(manifest, root, params, work_dir, camera_latency_s)
    if not jobs:
        raise CurationError(f"{manifest_path}: the manifest lists no clips")
    work_dir.mkdir(parents=True, exist_ok=True)
    emit(CurationEvent("start", total=len(jobs)))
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
            table = pq.read_table(job.cache_path).replace_schema_metadata(None)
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
        software_version=_software_version(),
        fps=round(float(np.median([s.fps for s in all_s])), 3),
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
            )
            for j in jobs
        ],
        parameters=params,
        trims={
            s: (manifest.trim(s).head_frames, manifest.trim(s).tail_frames) for s in manifest.splits
        },
    )
    _write_bytes_atomic(out_dir / MANIFEST_FILE, manifest_path.read_bytes())
    _write_bytes_atomic(out_dir / INFO_FILE, (info.model_dump_json(indent=2) + "\n").encode())
    shutil.rmtree(work_dir)
    emit(CurationEvent("done", done=sum(s.rows for s in all_s), total=len(jobs)))
    return info
