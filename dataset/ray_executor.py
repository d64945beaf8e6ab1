"""Per-clip jobs as Ray tasks: a ``concurrent.futures.Executor`` over Ray, and a ``JobBackend``
that carries frame progress back through a Ray actor.

Ray is an optional extra (``forcekit[ray]``) and is imported only when one of these is made.
Tasks get what they would get on the local pool, i.e. paths and parameters, never file bytes:
sessions and datasets live on a filesystem every node of the cluster mounts at the same path,
and every node runs the same forcekit version.

- ``ray_session(address, num_cpus)``: connects to a running cluster (``address``, else the
  ``RAY_ADDRESS`` environment variable) or starts a local Ray of ``num_cpus`` CPUs for the run,
  and shuts down only what it started.
- ``RayExecutor``: ``submit(fn, *args)`` runs ``fn`` as a Ray task of one CPU; its future
  follows the task's object ref and, where a task raised, raises the task's own exception (not
  Ray's wrapper), so a domain error stays one clear line. Cancelling a future cancels its task.
  Any code that takes a ``concurrent.futures.Executor`` (``acq simulate``, an importer's
  per-file jobs) runs on it unchanged.
- ``RayBackend``: the ``JobBackend`` of ``dataset.executor.run_jobs``. Each task gets a
  ``ClipProgress`` that sends its frame reports to one progress actor, and ``drain`` takes
  them off it, so the run shows the same per-clip frame bars as on the local pool.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable, Iterator
from concurrent.futures import Executor, Future, InvalidStateError
from contextlib import contextmanager
from types import ModuleType, TracebackType
from typing import Any, ParamSpec, Self, TypeVar

from dataset.executor import ClipProgress, FrameReport

J = TypeVar("J")
R = TypeVar("R")
P = ParamSpec("P")

#: What to install when Ray is missing.
INSTALL_HINT = "pip install 'forcekit[ray]'"
#: How long closing waits for cancelled tasks to settle, s.
SETTLE_S = 30.0


class RayUnavailableError(ImportError):
    """The Ray executor was chosen but Ray is not installed."""


class RayStartError(RuntimeError):
    """Ray could not be started, or the cluster at the address could not be joined."""


def import_ray() -> ModuleType:
    """The ``ray`` module, or one line saying how to install it."""
    try:
        import ray
    except ImportError as exc:
        raise RayUnavailableError(
            f"--executor ray needs Ray, which is not installed ({INSTALL_HINT})"
        ) from exc
    return ray


@contextmanager
def ray_session(address: str | None = None, num_cpus: int | None = None) -> Iterator[ModuleType]:
    """Ray, connected for the block: to ``address`` (else ``RAY_ADDRESS``) if given, else a
    local Ray of ``num_cpus`` CPUs started for the block. A Ray this process already joined is
    used as it is and left running."""
    ray = import_ray()
    if ray.is_initialized():
        yield ray
        return
    target = address or os.environ.get("RAY_ADDRESS") or None
    try:
        if target is not None:
            ray.init(address=target, logging_level="WARNING", log_to_driver=True)
        else:
            ray.init(
                num_cpus=num_cpus,
                include_dashboard=False,
                logging_level="WARNING",
                log_to_driver=True,
            )
    except (ConnectionError, RuntimeError, ValueError) as exc:
        where = f"the Ray cluster at {target}" if target else "a local Ray"
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise RayStartError(f"cannot start or join {where}: {first}") from exc
    try:
        yield ray
    finally:
        ray.shutdown()


def _invoke(fn: Callable[..., R], args: tuple[Any, ...], kwargs: dict[str, Any]) -> R:
    """The body of every Ray task: call ``fn`` (a module-level function, sent by reference)."""
    return fn(*args, **kwargs)


class _RayFuture(Future[R]):
    """A future that follows one Ray task; cancelling it cancels the task."""

    def __init__(self, ray: ModuleType, ref: Any) -> None:
        super().__init__()
        self._ray = ray
        self.ref = ref

    def cancel(self) -> bool:
        """Cancel the Ray task (a running one is interrupted) and this future."""
        if self.done():
            return False
        self._ray.cancel(self.ref)
        return super().cancel()

    def settle(self, source: Future[Any]) -> None:
        """Take the outcome of the ref's own future; a task's error as the task raised it."""
        if self.cancelled():
            return
        try:
            exc = source.exception()
            if exc is None:
                self.set_result(source.result())
            else:
                cause = getattr(exc, "cause", None)
                self.set_exception(cause if isinstance(cause, BaseException) else exc)
        except InvalidStateError:  # cancelled between the check and the set
            pass


class RayExecutor(Executor):
    """``concurrent.futures.Executor`` whose tasks are Ray tasks of ``num_cpus`` CPUs each.

    Needs a connected Ray (``ray_session``). ``shutdown(wait=True)`` waits for every task
    submitted through it (the cancelled ones included) to settle.
    """

    def __init__(self, num_cpus: float = 1.0) -> None:
        self._ray = import_ray()
        if not self._ray.is_initialized():
            raise RuntimeError("RayExecutor needs a connected Ray (use ray_session)")
        self._remote = self._ray.remote(num_cpus=num_cpus, max_retries=0)(_invoke)
        self._lock = threading.Lock()
        self._futures: list[_RayFuture[Any]] = []
        self._closed = False

    def submit(self, fn: Callable[P, R], /, *args: P.args, **kwargs: P.kwargs) -> Future[R]:
        """Run ``fn(*args, **kwargs)`` as a Ray task; its future."""
        with self._lock:
            if self._closed:
                raise RuntimeError("cannot submit to a RayExecutor after shutdown")
            ref = self._remote.remote(fn, args, kwargs)
            fut: _RayFuture[R] = _RayFuture(self._ray, ref)
            self._futures.append(fut)
        ref.future().add_done_callback(fut.settle)
        return fut

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        """Refuse new tasks; cancel the unfinished ones if asked; wait for all to settle."""
        with self._lock:
            self._closed = True
            futures = list(self._futures)
        if cancel_futures:
            for fut in futures:
                fut.cancel()
        if wait and futures:
            self._ray.wait([f.ref for f in futures], num_returns=len(futures), timeout=SETTLE_S)


class _ProgressSink:
    """The progress actor's state: frame reports in arrival order until drained."""

    def __init__(self) -> None:
        self._reports: list[tuple[str, int, int]] = []

    def put(self, clip: str, done: int, total: int) -> None:
        """Keep one report."""
        self._reports.append((clip, done, total))

    def drain(self) -> list[tuple[str, int, int]]:
        """The reports kept since the last call."""
        out, self._reports = self._reports, []
        return out


class _ActorProgress:
    """A picklable ``ClipProgress`` that sends each report to the progress actor.

    Reports go without waiting, except a clip's last one (``done == total``): the task waits
    until the actor holds it, so every report of a clip is drained before the clip's result
    is seen, as on the local pool.
    """

    def __init__(self, sink: Any) -> None:
        self.sink = sink

    def __call__(self, clip: str, done: int, total: int) -> None:
        ref = self.sink.put.remote(clip, done, total)
        if done >= total:
            import ray

            ray.get(ref)


class RayBackend:
    """``dataset.executor.JobBackend`` on Ray: tasks as on ``RayExecutor``, frame progress
    through one actor (of no CPU, so it never takes a task's slot). Needs a connected Ray."""

    def __init__(self) -> None:
        self.executor = RayExecutor()
        ray = self.executor._ray
        self._ray = ray
        self._sink = ray.remote(num_cpus=0)(_ProgressSink).remote()
        self._progress = _ActorProgress(self._sink)

    def submit(self, task: Callable[[J, ClipProgress | None], R], job: J) -> Future[R]:
        """Run ``task(job, progress)`` as a Ray task; its reports go to the actor."""
        return self.executor.submit(task, job, self._progress)

    def drain(self) -> list[FrameReport]:
        """The reports the actor holds now, oldest first."""
        return [FrameReport(*r) for r in self._ray.get(self._sink.drain.remote())]

    def close(self) -> None:
        """Cancel what has not finished, wait for it to settle, end the actor."""
        try:
            self.executor.shutdown(wait=True, cancel_futures=True)
        finally:
            self._ray.kill(self._sink)

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
