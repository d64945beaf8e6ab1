"""Running the demo's steps: each a subprocess of the same ``acq``, reused when it finished.

Each step's output goes to ``DIR/logs/STEP.log``. A step that finished leaves a marker
``DIR/.done/STEP`` (JSON: the command, its wall time); the next demo in the same folder reuses
it when the marker's command is the same and its outputs exist. A step whose command changed
runs again, and so does every step that reads its outputs (directly or further down). A failed
step stops the demo (:class:`StepFailedError`, with the tail of its log).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Protocol

from cli.demo.errors import DemoError, StepFailedError
from cli.demo.modes import DemoParams
from cli.demo.plan import (
    DATASET_REPORT_FILE,
    DONE_DIR,
    LOGS_DIR,
    LOOPRATE_FILE,
    REPORT_FILE,
    SCORE_DIR,
    Step,
    StepResult,
    plan_steps,
)
from cli.demo.report import DemoResult, render_report

#: Lines of a failed step's log shown with the error.
TAIL_LINES = 30


class StepRunner(Protocol):
    """Runs one step's command in ``cwd``, its output into ``log``; returns the exit code."""

    def __call__(self, step: Step, cwd: Path, log: Path, on_line: Callable[[str], None]) -> int: ...


class DemoObserver(Protocol):
    """Told about every change of the steps' state (the progress display)."""

    def update(self, results: Sequence[StepResult]) -> None: ...


# --------------------------------------------------------------------------------------------
# Reuse of finished steps


def marker_path(out_dir: Path, step: Step) -> Path:
    """``DIR/.done/STEP``: written only after the step's command exited 0."""
    return out_dir / DONE_DIR / step.name


def read_marker(out_dir: Path, step: Step) -> dict[str, Any] | None:
    """The step's marker, or ``None`` when missing or unreadable (then the step runs)."""
    return _read_json(marker_path(out_dir, step))


def write_marker(out_dir: Path, step: Step, wall_s: float) -> None:
    """Record that ``step`` finished (atomically: a temporary file renamed)."""
    path = marker_path(out_dir, step)
    path.parent.mkdir(parents=True, exist_ok=True)
    body = {
        "step": step.name,
        "command": step.command,
        "wall_s": round(wall_s, 3),
        "finished_utc": datetime.now(UTC).isoformat(timespec="seconds"),
    }
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(body, indent=2) + "\n", encoding="utf-8")
    tmp.replace(path)


def is_reusable(out_dir: Path, step: Step) -> bool:
    """The marker names this exact command and every output still exists."""
    marker = read_marker(out_dir, step)
    if marker is None or marker.get("command") != step.command:
        return False
    return all((out_dir / o).exists() for o in step.outputs)


def clear_outputs(out_dir: Path, step: Step) -> None:
    """Remove the step's marker and outputs, so its command starts clean."""
    marker_path(out_dir, step).unlink(missing_ok=True)
    root = out_dir.resolve()
    for rel in step.outputs:
        target = (out_dir / rel).resolve()
        if root not in target.parents:
            raise DemoError(f"step {step.name}: output {rel!r} lies outside {out_dir}")
        if target.is_dir() and not target.is_symlink():
            shutil.rmtree(target)
        elif target.exists() or target.is_symlink():
            target.unlink()


# --------------------------------------------------------------------------------------------
# Running


def acq_program() -> list[str]:
    """How to start this same ``acq``: the console script beside the interpreter, else -c."""
    script = Path(sys.executable).with_name("acq")
    if script.is_file() and os.access(script, os.X_OK):
        return [str(script)]
    return [sys.executable, "-c", "from cli.app import main; main()"]


def subprocess_runner(step: Step, cwd: Path, log: Path, on_line: Callable[[str], None]) -> int:
    """Run ``acq ARGS`` in ``cwd``; stdout and stderr go to ``log``, each line to ``on_line``."""
    env = dict(os.environ)
    env.update(step.env)
    env["PYTHONUNBUFFERED"] = "1"
    env.setdefault("COLUMNS", "120")
    argv = [*acq_program(), *step.args]
    with log.open("w", encoding="utf-8") as sink:
        sink.write(f"$ {step.command}\n")
        sink.flush()
        proc = subprocess.Popen(
            argv,
            cwd=cwd,
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            encoding="utf-8",
            errors="replace",
            bufsize=1,
        )
        if proc.stdout is None:
            raise DemoError(f"step {step.name}: no output pipe")
        try:
            for line in proc.stdout:
                sink.write(line)
                # Progress bars redraw with carriage returns: show the newest part.
                shown = line.rstrip("\n").split("\r")[-1].strip()
                if shown:
                    on_line(shown)
        except BaseException:
            proc.terminate()
            proc.wait()
            raise
        finally:
            proc.stdout.close()
        return proc.wait()


def log_tail(log: Path, lines: int = TAIL_LINES) -> str:
    """The last ``lines`` lines of a log (empty when it cannot be read)."""
    try:
        text = log.read_text(encoding="utf-8", errors="replace")
    except OSError:
        return ""
    return "\n".join(text.replace("\r", "\n").splitlines()[-lines:])


def run_steps(
    out_dir: Path,
    steps: Sequence[Step],
    runner: StepRunner = subprocess_runner,
    observer: DemoObserver | None = None,
) -> list[StepResult]:
    """Run or reuse each step in order; raises :class:`StepFailedError` at the first failure."""
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / LOGS_DIR).mkdir(exist_ok=True)
    results = [StepResult(step=s, log=out_dir / LOGS_DIR / f"{s.name}.log") for s in steps]
    ran: set[str] = set()

    def notify() -> None:
        if observer is not None:
            observer.update(results)

    notify()
    for res in results:
        step = res.step
        upstream_ran = any(n in ran for n in step.needs)
        if not upstream_ran and is_reusable(out_dir, step):
            marker = read_marker(out_dir, step) or {}
            wall = marker.get("wall_s")
            res.status = "reused"
            res.wall_s = float(wall) if isinstance(wall, int | float) else None
            notify()
            continue
        clear_outputs(out_dir, step)
        res.status, res.started = "running", time.monotonic()
        notify()

        def on_line(line: str, res: StepResult = res) -> None:
            res.last_line = line
            notify()

        log = res.log if res.log is not None else out_dir / LOGS_DIR / f"{step.name}.log"
        rc = runner(step, out_dir, log, on_line)
        res.wall_s = time.monotonic() - res.started
        if rc != 0:
            res.status = "failed"
            notify()
            raise StepFailedError(step, rc, log, log_tail(log))
        write_marker(out_dir, step, res.wall_s)
        res.status = "done"
        ran.add(step.name)
        notify()
    return results


def _read_json(path: Path) -> dict[str, Any] | None:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def run_demo(
    out_dir: Path,
    params: DemoParams,
    device: str,
    runner: StepRunner | None = None,
    observer: DemoObserver | None = None,
    workers: int | None = None,
) -> DemoResult:
    """Run the whole demo into ``out_dir`` and write its report (``DIR/report.md``).

    ``runner`` defaults to :func:`subprocess_runner`; ``workers`` (simulation and curation
    processes) to the machine's CPU count.
    """
    if out_dir.exists() and not out_dir.is_dir():
        raise DemoError(f"--out {out_dir} exists and is not a folder")
    n_workers = workers if workers is not None else max(1, os.cpu_count() or 1)
    steps = plan_steps(params, device, n_workers)
    t0 = time.monotonic()
    results = run_steps(out_dir, steps, runner=runner or subprocess_runner, observer=observer)
    wall = time.monotonic() - t0
    scores = _read_json(out_dir / SCORE_DIR / "scores.json")
    looprate = _read_json(out_dir / LOOPRATE_FILE)
    plots = sorted((out_dir / SCORE_DIR).glob("*.png")) if (out_dir / SCORE_DIR).is_dir() else []
    dataset_page = out_dir / DATASET_REPORT_FILE
    result = DemoResult(
        out_dir=out_dir,
        params=params,
        device=device,
        results=results,
        wall_s=wall,
        report=out_dir / REPORT_FILE,
        scores=scores,
        looprate=looprate,
        plots=plots,
        dataset_report=dataset_page if dataset_page.is_file() else None,
    )
    result.report.write_text(render_report(result), encoding="utf-8")
    return result
