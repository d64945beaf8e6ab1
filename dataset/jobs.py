"""Curation jobs: one per manifest clip, what its result depends on, and the result's cache.

A ``ClipJob`` is what crosses to wherever the clip is curated (small and picklable); a
``ClipSummary`` is what comes back (everything of the clip but its rows). The rows wait in a
cache file, ``OUT/.work/{clip}.arrow`` (Arrow IPC: written as the rows lie in memory, read back
memory-mapped), whose schema metadata holds the summary and the key it was computed under; an
interrupted run resumes from every whole, matching cache file.

Every source's bytes are checked against the manifest's sha256 before its clip is cached or
trusted: beside the curation on the worker (``source_checked``), or, for a local pool, by the
run's own process (``RunChecks``) while the pool's workers start, and the worker then leaves its
rows pending until the run commits them (``commit_cached``).
"""

from __future__ import annotations

import json
import os
import threading
from collections.abc import Iterator, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import pyarrow as pa
from pyarrow import ipc

from dataset.errors import CurationError, SourceChangedError, SourceMismatchError
from dataset.stats import RunningStats
from schemas.conditions import ClipName
from schemas.dataset import CurationParameters, FeatureStats
from schemas.errors import SchemaError
from schemas.files import TEMP_SUFFIX, HashStoppedError, atomic_path, sha256_file
from schemas.manifest import Split, SplitManifest, Trim
from schemas.session import CropBox, SessionInfo

#: Where per-clip results wait until the shards are written.
WORK_DIR = ".work"
#: The suffix of a cached clip's file under ``WORK_DIR``.
CACHE_SUFFIX = ".arrow"
#: The schema-metadata key of a cached clip result.
_CACHE_KEY = b"forcekit_clip"


@dataclass(frozen=True)
class ClipSummary:
    """Everything of a curated clip but its rows (small, crosses process boundaries).

    ``stats`` holds the clip's ``state``, ``force`` and ``torque`` statistics; ``clock_fit``
    what ``info.json`` records per device; ``image_size`` is (width, height) in pixels.
    """

    clip: str
    rows: int
    stats: dict[str, RunningStats]
    clock_fit: dict[str, dict[str, float]]
    crop_box: CropBox | None
    fps: float
    image_size: tuple[int, int]
    salvaged: str = ""
    """What a damaged source lost (curated with ``--salvage``); empty when it was intact."""
    cached: bool = False

    def to_json(self) -> str:
        """The summary as the cache stores it (``cached`` is not stored)."""
        return json.dumps(
            {
                "clip": self.clip,
                "rows": self.rows,
                "stats": {k: v.to_feature_stats().model_dump() for k, v in self.stats.items()},
                "clock_fit": self.clock_fit,
                "crop_box": None if self.crop_box is None else self.crop_box.model_dump(),
                "fps": self.fps,
                "image_size": list(self.image_size),
                "salvaged": self.salvaged,
            }
        )

    @classmethod
    def from_json(cls, text: str) -> ClipSummary:
        """A summary read back from the cache (``cached`` is set)."""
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
            salvaged=str(raw.get("salvaged", "")),
            cached=True,
        )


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
    salvage: bool = False
    """Curate a damaged source's intact chunks (else a damaged source is refused)."""
    checked_by_run: bool = False
    """The run checks the source's hash itself (``RunChecks``): the task does not, and leaves
    its rows at ``pending_path`` for the run to commit once the hash matches."""

    @property
    def cache_path(self) -> Path:
        """Where the clip's rows wait (a table of ``shard_schema()``, Arrow IPC)."""
        return self.work_dir / f"{self.clip}{CACHE_SUFFIX}"

    @property
    def pending_path(self) -> Path:
        """Where a ``checked_by_run`` task leaves the rows until the run commits them (a
        temporary's name, so that a run killed meanwhile leaves nothing a rerun would trust)."""
        return self.work_dir / f".{self.clip}.pending{TEMP_SUFFIX}"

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


def check_source(job: ClipJob, stop: threading.Event | None = None) -> None:
    """Refuse a source whose bytes differ from the manifest's hash (``HashStoppedError`` once
    ``stop`` is set)."""
    try:
        actual = sha256_file(job.source, stop=None if stop is None else stop.is_set)
    except OSError as exc:
        raise CurationError(f"{job.source}: cannot read source: {exc.strerror or exc}") from exc
    if actual != job.sha256:
        raise SourceChangedError(
            f"clip {job.clip}: {job.source} has sha256 {actual}, the manifest says {job.sha256}; "
            "the source changed since the manifest was built"
        )


def check_session(job: ClipJob, info: SessionInfo) -> None:
    """Refuse a source whose own ``session`` metadata is another clip than its manifest entry
    (a manifest whose paths and hashes were swapped between clips, say): the clip's name,
    configuration, material, tool and index must all agree."""
    expected = ClipName.parse(job.clip)
    actual = info.clip
    fields = ("configuration", "material", "tool", "index")
    differ = [
        f"{name} {getattr(actual, name)} (manifest: {getattr(expected, name)})"
        for name in fields
        if getattr(actual, name) != getattr(expected, name)
    ]
    if differ:
        raise SourceMismatchError(
            f"clip {job.clip}: {job.source} records clip {actual.name} by its session "
            f"metadata ({', '.join(differ)}); the manifest entry's path does not belong to it"
        )


@contextmanager
def source_checked(job: ClipJob) -> Iterator[Future[None]]:
    """``check_source`` on a thread beside the block (hashlib and file reads release the GIL,
    so the hash overlaps reading and decoding instead of adding a pass before them).

    The block calls ``result()`` on the future before it trusts what it read; leaving the block
    with an error waits for the check too, and a changed source is the error raised then (the
    block's own error, e.g. a chunk that no longer decompresses, is its cause).
    """
    pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix=f"sha256-{job.clip}")
    check = pool.submit(check_source, job)
    try:
        yield check
    except BaseException as exc:
        source_error = check.exception()
        if source_error is not None and source_error is not exc:
            raise source_error from exc
        raise
    finally:
        pool.shutdown(wait=True)


def load_cached(job: ClipJob) -> ClipSummary | None:
    """The cached summary of ``job`` if a whole, matching result is under ``.work/``."""
    if not job.cache_path.exists():
        return None
    try:
        with pa.memory_map(str(job.cache_path)) as source:
            meta = ipc.open_file(source).schema.metadata or {}
    except (OSError, pa.ArrowInvalid):
        return None
    raw = meta.get(_CACHE_KEY)
    if raw is None:
        return None
    entry = json.loads(raw)
    if entry.get("key") != job.cache_key:
        return None
    return ClipSummary.from_json(entry["summary"])


def store_cached(job: ClipJob, table: pa.Table, summary: ClipSummary) -> None:
    """Cache a clip's rows with its summary and key (the file appears whole or not at all), at
    ``pending_path`` for a ``checked_by_run`` job, else at ``cache_path``."""
    entry = json.dumps({"key": job.cache_key, "summary": summary.to_json()})
    tagged = table.replace_schema_metadata(
        {**(table.schema.metadata or {}), _CACHE_KEY: entry.encode()}
    )
    path = job.pending_path if job.checked_by_run else job.cache_path
    try:
        with (
            atomic_path(path) as tmp,
            pa.OSFile(str(tmp), "wb") as sink,
            ipc.new_file(sink, tagged.schema) as writer,
        ):
            writer.write_table(tagged)
    except OSError as exc:
        raise CurationError(
            f"clip {job.clip}: cannot write its cache {path}: {exc.strerror or exc}"
        ) from exc


def commit_cached(job: ClipJob) -> None:
    """Move a ``checked_by_run`` job's pending rows to its cache (once its source checked)."""
    os.replace(job.pending_path, job.cache_path)


def read_cached_rows(job: ClipJob) -> pa.Table:
    """A cached clip's rows, without the cache's metadata (as the shards take them), mapped
    from the file rather than copied."""
    with pa.memory_map(str(job.cache_path)) as source:
        table = ipc.open_file(source).read_all()
    return table.replace_schema_metadata(None)


class RunChecks:
    """The run's own check of its jobs' sources, on one thread, in job order, from the moment
    the pool is asked to start: its workers then hash nothing.

    A worker's hash costs about 0.25 s of CPU per 250 MB session, and with a worker on every
    core it adds to each worker's run; the run's process is idle meanwhile, and its first
    sources are hashed while the pool's fork server still imports curation.
    """

    def __init__(self, jobs: Sequence[ClipJob]) -> None:
        self._checks: dict[str, Future[None]] = {j.clip: Future() for j in jobs}
        self._stop = threading.Event()
        self._thread = threading.Thread(
            target=self._run, args=(list(jobs),), name="source-checks", daemon=True
        )
        self._thread.start()

    def _run(self, jobs: list[ClipJob]) -> None:
        for job in jobs:
            check = self._checks[job.clip]
            if self._stop.is_set():
                check.cancel()
                continue
            try:
                check_source(job, self._stop)
            except HashStoppedError:
                check.cancel()
            except BaseException as exc:  # handed to whoever waits for the clip
                check.set_exception(exc)
            else:
                check.set_result(None)

    def wait(self, job: ClipJob) -> None:
        """Wait for ``job``'s check; its error (``SourceChangedError``, an unreadable source)
        if it failed."""
        self._checks[job.clip].result()

    def first_failure(self) -> BaseException | None:
        """The error of the first check that has failed so far (None while none has)."""
        for check in self._checks.values():
            if check.done() and not check.cancelled() and check.exception() is not None:
                return check.exception()
        return None

    def close(self) -> None:
        """Stop checking (the check under way ends within a block) and wait for the thread."""
        self._stop.set()
        self._thread.join()


def resolve_sessions_root(manifest: SplitManifest, manifest_path: Path) -> Path:
    """The manifest's sessions root: an absolute path as given, a relative one against the
    manifest's own folder (never the working directory, so a run from elsewhere reads the same
    sessions)."""
    root = Path(manifest.sessions_root)
    if root.is_absolute():
        return root
    return manifest_path.parent / root


def plan_jobs(
    manifest: SplitManifest,
    sessions_root: Path,
    params: CurationParameters,
    work_dir: Path,
    camera_latency_s: float | None = None,
) -> list[ClipJob]:
    """One job per manifest source, in the manifest's split order."""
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
