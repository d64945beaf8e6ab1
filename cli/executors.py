"""``--executor process|ray`` and ``--ray-address``: where a command's per-clip jobs run.

A command declares the two options with ``ExecutorOption`` and ``RayAddressOption`` and opens
what its library call takes: ``job_backend`` for ``dataset.executor.run_jobs`` callers (frame
progress comes back), ``futures_executor`` for code that takes any
``concurrent.futures.Executor``. Both yield None for ``process``: the library then runs its own
local pool of ``--workers``. Ray is imported only for ``ray``; missing, it is one error line.
"""

from __future__ import annotations

from collections.abc import Iterator
from concurrent.futures import Executor
from contextlib import ExitStack, contextmanager
from typing import Annotated

import typer

from cli.errors import fail
from dataset.executor import JobBackend

#: The executors a command offers.
EXECUTORS = ("process", "ray")

ExecutorOption = Annotated[
    str,
    typer.Option(
        "--executor",
        help="Where per-clip jobs run: 'process' (a local pool of --workers) or 'ray' "
        "(Ray tasks; see --ray-address).",
    ),
]
RayAddressOption = Annotated[
    str | None,
    typer.Option(
        "--ray-address",
        help="Ray cluster to run on, e.g. HEAD:6379 (default: RAY_ADDRESS, else a local Ray "
        "of --workers CPUs started for the run).",
    ),
]


def check_executor(executor: str, ray_address: str | None) -> None:
    """Refuse an unknown executor, or a Ray address without the Ray executor."""
    if executor not in EXECUTORS:
        raise fail(f"--executor {executor!r}: expected process or ray")
    if ray_address is not None and executor != "ray":
        raise fail("--ray-address needs --executor ray")


@contextmanager
def futures_executor(
    executor: str, workers: int, ray_address: str | None
) -> Iterator[Executor | None]:
    """A Ray ``Executor`` for ``ray`` (its Ray up for the block), None for ``process``."""
    check_executor(executor, ray_address)
    if executor == "process":
        yield None
        return
    from dataset.ray_executor import RayExecutor

    with _ray(workers, ray_address):
        pool = RayExecutor()
        try:
            yield pool
        finally:
            pool.shutdown(wait=True, cancel_futures=True)


@contextmanager
def job_backend(
    executor: str, workers: int, ray_address: str | None
) -> Iterator[JobBackend | None]:
    """A Ray ``JobBackend`` (frame progress through an actor) for ``ray``, None for ``process``."""
    check_executor(executor, ray_address)
    if executor == "process":
        yield None
        return
    from dataset.ray_executor import RayBackend

    with _ray(workers, ray_address), RayBackend() as backend:
        yield backend


@contextmanager
def _ray(workers: int, ray_address: str | None) -> Iterator[None]:
    from dataset.ray_executor import RayStartError, RayUnavailableError, import_ray, ray_session

    try:
        import_ray()
    except RayUnavailableError as exc:
        raise fail(str(exc)) from exc
    stack = ExitStack()
    try:
        stack.enter_context(ray_session(ray_address, num_cpus=workers))
    except RayStartError as exc:
        raise fail(str(exc)) from exc
    with stack:
        yield
