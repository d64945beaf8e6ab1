"""Running jobs inline, on any concurrent.futures executor, and on a backend with its own
progress channel (the seam a cluster executor plugs into)."""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from typing import TypeVar

import pytest

from dataset.executor import ClipProgress, FrameReport, JobBackend, run_jobs

J = TypeVar("J")
R = TypeVar("R")


def _square(job: int, progress: ClipProgress | None) -> int:
    if progress is not None:
        progress(f"clip{job}", 1, 2)
        progress(f"clip{job}", 2, 2)
    return job * job


class _Recorder:
    def __init__(self) -> None:
        self.frames: list[FrameReport] = []
        self.finished: dict[int, int] = {}
        self.order: list[int] = []

    def on_frames(self, clip: str, done: int, total: int) -> None:
        self.frames.append(FrameReport(clip, done, total))

    def done(self, job: int, result: int) -> None:
        self.finished[job] = result
        self.order.append(job)


def test_inline_runs_in_job_order_and_reports_every_frame() -> None:
    rec = _Recorder()
    run_jobs(_square, [3, 1, 2], rec.on_frames, rec.done)
    assert rec.order == [3, 1, 2]
    assert rec.finished == {3: 9, 1: 1, 2: 4}
    assert rec.frames == [FrameReport(f"clip{j}", d, 2) for j in (3, 1, 2) for d in (1, 2)]


def test_a_plain_executor_runs_every_job_without_frame_reports() -> None:
    rec = _Recorder()
    with ThreadPoolExecutor(2) as pool:
        run_jobs(_square, [1, 2, 3, 4], rec.on_frames, rec.done, executor=pool)
    assert rec.finished == {1: 1, 2: 4, 3: 9, 4: 16}
    assert rec.frames == []


class _ChannelBackend:
    """A backend with a progress channel of its own: tasks report to a list it drains."""

    def __init__(self) -> None:
        self.channel: list[FrameReport] = []

    def report(self, clip: str, done: int, total: int) -> None:
        self.channel.append(FrameReport(clip, done, total))

    def submit(self, task: Callable[[J, ClipProgress | None], R], job: J) -> Future[R]:
        fut: Future[R] = Future()
        fut.set_result(task(job, self.report))
        return fut

    def drain(self) -> list[FrameReport]:
        out, self.channel = self.channel, []
        return out


def test_a_backend_with_its_own_channel_carries_frame_reports_back() -> None:
    rec = _Recorder()
    backend: JobBackend = _ChannelBackend()
    run_jobs(_square, [5, 6], rec.on_frames, rec.done, executor=backend)
    assert rec.finished == {5: 25, 6: 36}
    assert sorted(rec.frames) == sorted(
        FrameReport(f"clip{j}", d, 2) for j in (5, 6) for d in (1, 2)
    )


class _TaskError(Exception):
    pass


def _fail_on_two(job: int, progress: ClipProgress | None) -> int:
    if job == 2:
        raise _TaskError(f"job {job}")
    return job


def test_a_failing_task_propagates_from_the_executor() -> None:
    rec = _Recorder()
    with ThreadPoolExecutor(1) as pool, pytest.raises(_TaskError, match="job 2"):
        run_jobs(_fail_on_two, [1, 2, 3], rec.on_frames, rec.done, executor=pool)
    assert 2 not in rec.finished


class _SaysMoreError(Exception):
    pass


@pytest.mark.parametrize("where", ["inline", "executor"])
def test_failed_sees_the_failing_job_and_may_raise_an_error_that_says_more(where: str) -> None:
    rec = _Recorder()
    seen: list[tuple[int, str]] = []

    def failed(job: int, exc: BaseException) -> None:
        seen.append((job, str(exc)))
        raise _SaysMoreError(f"job {job} failed") from exc

    with ThreadPoolExecutor(1) as pool, pytest.raises(_SaysMoreError, match="job 2") as caught:
        run_jobs(
            _fail_on_two,
            [1, 2, 3],
            rec.on_frames,
            rec.done,
            failed=failed,
            executor=pool if where == "executor" else None,
        )
    assert seen == [(2, "job 2")]
    assert isinstance(caught.value.__cause__, _TaskError)
    assert 2 not in rec.finished


def test_a_failed_that_returns_lets_the_tasks_own_error_propagate() -> None:
    seen: list[int] = []
    rec = _Recorder()
    with pytest.raises(_TaskError, match="job 2"):
        run_jobs(
            _fail_on_two, [1, 2, 3], rec.on_frames, rec.done, failed=lambda j, _e: seen.append(j)
        )
    assert seen == [2]
    assert rec.order == [1]
