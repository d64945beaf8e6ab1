"""Where curation jobs run: inline, on a local process pool, or on any ``concurrent.futures``
executor (a cluster's, say), with frame progress carried back to the run.

A task is a module-level function ``task(job, progress) -> result``, so that it pickles by
reference and can cross to a worker. ``progress`` has one shape everywhere, a ``ClipProgress``
callable, or is None where the task runs without a way back for it.

A ``JobBackend`` submits tasks and returns the frame reports its workers made since the last
call (``drain``). Inline runs (one worker, no executor) call the tasks in turn on the calling
thread with the run's own progress callable. Two backends ship:

- ``ProcessPoolBackend``: a local pool whose workers a fork server starts; each worker reports
  on a multiprocessing queue its initializer hands it, and ends when the run's process ends
  (killed, say), so no worker goes on writing and the fork server and resource tracker exit.
- ``ExecutorBackend``: any ``concurrent.futures.Executor``; its tasks report no frame progress
  (a job is reported when it finishes).

An executor with a channel of its own is one more ``JobBackend``: its ``submit`` passes each
task a picklable ``ClipProgress`` that puts reports on the channel, and its ``drain`` takes
them off. ``dataset.ray_executor.RayBackend`` is one (Ray tasks, a Ray actor as the channel).
"""

from __future__ import annotations

import os
import queue
import select
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Executor, Future, ProcessPoolExecutor, wait
from functools import partial
from multiprocessing import get_context
from multiprocessing.queues import Queue
from types import TracebackType
from typing import NamedTuple, Protocol, Self, TypeVar

J = TypeVar("J")
R = TypeVar("R")

#: Called as ``progress(clip, frames_done, frames_total)`` while a clip's frames are processed.
ClipProgress = Callable[[str, int, int], None]
#: How long the run waits for a finished job before it passes on the frame reports, s.
POLL_S = 0.25


class FrameReport(NamedTuple):
    """One progress report of a clip's frames, as it crosses from a worker."""

    clip: str
    done: int
    total: int


class JobBackend(Protocol):
    """Somewhere tasks run besides the calling thread."""

    def submit(self, task: Callable[[J, ClipProgress | None], R], job: J) -> Future[R]:
        """Start ``task(job, progress)``; its future."""
        ...

    def drain(self) -> list[FrameReport]:
        """The frame reports that arrived since the last call, oldest first."""
        ...


class ExecutorBackend:
    """Any ``concurrent.futures.Executor``: tasks run without frame progress."""

    def __init__(self, executor: Executor) -> None:
        self.executor = executor

    def submit(self, task: Callable[[J, ClipProgress | None], R], job: J) -> Future[R]:
        """Submit ``task(job, None)`` to the executor."""
        return self.executor.submit(task, job, None)

    def drain(self) -> list[FrameReport]:
        """Nothing: the executor has no way back for progress."""
        return []


#: The progress of a pool worker's tasks (set by the pool's initializer, once per process).
_WORKER_PROGRESS: ClipProgress | None = None


class _QueueProgress:
    """A ``ClipProgress`` that puts each report on a multiprocessing queue."""

    def __init__(self, sink: Queue[FrameReport]) -> None:
        self.sink = sink

    def __call__(self, clip: str, done: int, total: int) -> None:
        self.sink.put(FrameReport(clip, done, total))


def _init_worker(sink: Queue[FrameReport], parent_pid: int) -> None:
    """A pool worker's start: its progress queue, and death with the run's process."""
    global _WORKER_PROGRESS  # noqa: PLW0603 (one per worker process, set once)
    _WORKER_PROGRESS = _QueueProgress(sink)
    die_with(parent_pid)


#: The exit status of a worker whose run's process died.
ORPHAN_EXIT = 70
#: How often a worker without pidfds looks for its run's process, s.
ORPHAN_POLL_S = 0.5


def die_with(pid: int) -> None:
    """End this process as soon as process ``pid`` ends.

    A pool worker is a child of the fork server, not of the run's process, and holds the
    pipes that keep the fork server and the resource tracker alive; a parent-death signal
    (``PR_SET_PDEATHSIG``) would watch the fork server, which never dies first. So the worker
    watches the run's process itself: a Linux pidfd, readable once it exits, else a poll.
    """
    try:
        fd = os.pidfd_open(pid)
    except ProcessLookupError:
        os._exit(ORPHAN_EXIT)
    except (AttributeError, OSError):
        threading.Thread(target=_poll_pid, args=(pid,), name="orphan-watch", daemon=True).start()
        return
    threading.Thread(target=_wait_pidfd, args=(fd,), name="orphan-watch", daemon=True).start()


def _wait_pidfd(fd: int) -> None:
    select.select([fd], [], [])
    os._exit(ORPHAN_EXIT)


def _poll_pid(pid: int) -> None:
    while True:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            os._exit(ORPHAN_EXIT)
        except PermissionError:
            pass
        time.sleep(ORPHAN_POLL_S)


def _pool_task(task: Callable[[J, ClipProgress | None], R], job: J) -> R:
    return task(job, _WORKER_PROGRESS)


class ProcessPoolBackend:
    """A local process pool: ``workers`` processes forked by a fork server that was started
    clean (no threads of ours) with ``preload`` imported, so each worker starts warm."""

    def __init__(self, workers: int, preload: Sequence[str] = ()) -> None:
        ctx = get_context("forkserver")
        ctx.set_forkserver_preload(list(preload))
        self._sink: Queue[FrameReport] = ctx.Queue()
        try:
            self._pool = ProcessPoolExecutor(
                workers,
                mp_context=ctx,
                initializer=_init_worker,
                initargs=(self._sink, os.getpid()),
            )
        except BaseException:
            self._close_sink()
            raise

    def submit(self, task: Callable[[J, ClipProgress | None], R], job: J) -> Future[R]:
        """Submit ``task(job, progress)``; the worker's progress goes on the queue."""
        return self._pool.submit(_pool_task, task, job)

    def drain(self) -> list[FrameReport]:
        """The reports on the queue now."""
        out: list[FrameReport] = []
        while True:
            try:
                out.append(FrameReport(*self._sink.get_nowait()))
            except queue.Empty:
                return out

    def close(self) -> None:
        """Wait for the running tasks, stop the workers, close the queue."""
        try:
            self._pool.shutdown(wait=True)
        finally:
            self._close_sink()

    def _close_sink(self) -> None:
        self._sink.close()
        self._sink.join_thread()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def uses_local_pool(workers: int, executor: Executor | JobBackend | None) -> bool:
    """Whether ``run_jobs`` runs on a local process pool (no executor and more than one
    worker) rather than inline or on the given executor."""
    return executor is None and workers > 1


def run_jobs(
    task: Callable[[J, ClipProgress | None], R],
    jobs: Sequence[J],
    on_frames: ClipProgress,
    finished: Callable[[J, R], None],
    *,
    failed: Callable[[J, BaseException], None] | None = None,
    workers: int = 1,
    executor: Executor | JobBackend | None = None,
) -> None:
    """Run ``task`` for every job; ``finished(job, result)`` on the calling thread as each
    ends, ``on_frames`` for every frame report. Inline for one worker and no executor (in job
    order), else on ``executor`` or a local pool of ``workers`` (in order of completion).

    An error of a task or of a callback cancels the jobs not yet started and propagates; a
    task's error is first shown to ``failed(job, error)``, on the calling thread, which may
    raise an error that says more (it propagates instead).
    """
    if executor is not None:
        backend = ExecutorBackend(executor) if isinstance(executor, Executor) else executor
        _run_on(backend, task, jobs, on_frames, finished, failed)
        return
    if not uses_local_pool(workers, executor):
        for job in jobs:
            finished(job, _result_of(job, partial(task, job, on_frames), failed))
        return
    module = getattr(task, "__module__", None)
    with ProcessPoolBackend(workers, preload=[module] if module else []) as pool:
        _run_on(pool, task, jobs, on_frames, finished, failed)


def _result_of(
    job: J, get: Callable[[], R], failed: Callable[[J, BaseException], None] | None
) -> R:
    try:
        return get()
    except BaseException as exc:
        if failed is not None:
            failed(job, exc)
        raise


def _run_on(
    backend: JobBackend,
    task: Callable[[J, ClipProgress | None], R],
    jobs: Sequence[J],
    on_frames: ClipProgress,
    finished: Callable[[J, R], None],
    failed: Callable[[J, BaseException], None] | None,
) -> None:
    pending: dict[Future[R], J] = {backend.submit(task, job): job for job in jobs}
    try:
        while pending:
            done, _ = wait(pending, timeout=POLL_S, return_when=FIRST_COMPLETED)
            _report(backend, on_frames)
            for fut in done:
                job = pending.pop(fut)
                finished(job, _result_of(job, fut.result, failed))
        _report(backend, on_frames)
    finally:
        for fut in pending:
            fut.cancel()


def _report(backend: JobBackend, on_frames: ClipProgress) -> None:
    for clip, done, total in backend.drain():
        on_frames(clip, done, total)
