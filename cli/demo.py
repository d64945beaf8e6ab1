"""``acq demo``: the whole study end to end on the simulated rig, as a chain of ``acq`` commands.

Each step is a subprocess of the same ``acq`` (the console script beside ``sys.executable``),
run with the demo folder as its working directory and relative paths, so the report can list
the exact commands and a user can rerun any of them by hand from that folder:

- ``record``: ``acq record --simulated`` (drivers and fakes on loopback) → ``sessions-live/``
- ``simulate``: ``acq simulate --preset paper`` (the 42 clips) → ``sessions/``
- ``manifest``: ``acq manifest --preset paper`` → ``manifest.json``
- ``curate``: ``acq curate`` → ``dataset/``; ``verify``: ``acq verify dataset``
- ``train-{s,v,vs,rnn}``: ``acq train --model M`` → ``runs/M/``
- ``score``: ``acq score --physics`` (Table I, the physics baseline, plots) → ``score/``
- ``looprate``: ``acq bench loop-rate`` → ``looprate.json``; then the report, ``report.md``.

Each step's output goes to ``DIR/logs/STEP.log``. A step that finished leaves a marker
``DIR/.done/STEP`` (JSON: the command, its wall time); the next demo in the same folder reuses
it when the marker's command is the same and its outputs exist. A step whose command changed
runs again, and so does every step that reads its outputs (directly or further down). A failed
step stops the demo (:class:`StepFailedError`, with the tail of its log).

The budgets per mode are in :data:`MODES`.
"""

from __future__ import annotations

import json
import os
import shlex
import shutil
import subprocess
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Literal, Protocol

#: The live recording's clip (the study's first reference clip).
LIVE_CLIP = "C_M1_T1_01"
#: The models trained, in the order of the study's Table I.
MODELS: tuple[str, ...] = ("s", "v", "vs", "rnn")
MODEL_TITLES: dict[str, str] = {"s": "S", "v": "V", "vs": "V+S", "rnn": "RNN"}
#: Folder names and files in DIR (relative: commands run with DIR as working directory).
LIVE_DIR = "sessions-live"
SESSIONS_DIR = "sessions"
MANIFEST_FILE = "manifest.json"
DATASET_DIR = "dataset"
RUNS_DIR = "runs"
SCORE_DIR = "score"
LOOPRATE_FILE = "looprate.json"
REPORT_FILE = "report.md"
LOGS_DIR = "logs"
DONE_DIR = ".done"
#: Lines of a failed step's log shown with the error.
TAIL_LINES = 30

Mode = Literal["quick", "default", "full"]
StepStatus = Literal["pending", "running", "reused", "done", "failed"]


class DemoError(RuntimeError):
    """Root of the demo's errors (bad options, an unusable demo folder, a failed step)."""


class StepFailedError(DemoError):
    """A step's command exited non-zero; the demo stopped there."""

    def __init__(self, step: Step, returncode: int, log: Path, tail: str) -> None:
        self.step = step
        self.returncode = returncode
        self.log = log
        self.tail = tail
        super().__init__(
            f"step {step.name!r} failed (exit {returncode}): {step.command}\n"
            f"last lines of {log}:\n{tail}"
        )


# --------------------------------------------------------------------------------------------
# The parameters of each mode


@dataclass(frozen=True)
class TrainBudget:
    """One model's training budget; ``None`` leaves ``acq train``'s own default."""

    max_steps: int | None
    epochs: int | None
    batch_size: int | None


@dataclass(frozen=True)
class DemoParams:
    """Everything a mode changes. Sizes are ``WIDTHxHEIGHT`` strings as the commands take them."""

    mode: Mode
    budget_s: float
    """Wall-clock target of the whole demo, s (the issue's limit for the mode)."""
    record_s: float
    """Length of the live recording, s of real time."""
    record_size: str
    clip_s: float
    """Length of each of the 42 simulated clips, s (test clips lose 90 frames = 3 s to trims)."""
    sim_size: str
    curate_px: int
    """Side of the curated square images, px."""
    image_px: int
    """Network input side, px."""
    backbone: str
    backbone_width: int
    seq_len: int
    """RNN sequence length, steps."""
    s: TrainBudget
    v: TrainBudget
    vs: TrainBudget
    rnn: TrainBudget
    loop_iterations: int
    """Timed iterations per model of the loop-rate benchmark (same backbone and input size)."""
    loader_workers: int
    """DataLoader worker processes of ``acq train``."""
    torch_threads: int | None
    """``OMP_NUM_THREADS`` of the torch steps (train, score, bench); ``None`` leaves torch's."""

    def budget(self, model: str) -> TrainBudget:
        """The training budget of model ``s``, ``v``, ``vs`` or ``rnn``."""
        budgets = {"s": self.s, "v": self.v, "vs": self.vs, "rnn": self.rnn}
        if model not in budgets:
            raise DemoError(f"unknown model {model!r}: expected one of {', '.join(MODELS)}")
        return budgets[model]


# Why these numbers (measured on the 2-core development machine while other work kept its load
# at 5-9, so that a step's time varied up to 4x between runs). Simulating costs about 0.3 CPU-s
# per simulated second of a clip for the 1 kHz / 200 Hz streams alone, whatever the image size,
# so clip length is the main knob of the simulate step (42 x 8 s at 320x180: 123-158 s; 42 x 4 s
# at 160x90: 62-69 s). Clips stay >= 4 s because the paper preset trims 80 + 10 frames (3 s) of
# each test clip, and the preset needs all 42 clips in every mode. Each `acq train` costs
# 10-40 s before its first step (imports, reading the split) and validates on every val row per
# epoch (the RNN: rows x seq_len images, its slowest part), and `acq score` runs every test row
# through every model: so the image networks get 10-450 steps in 1-4 epochs, and the RNN a
# short sequence; S is cheap (an epoch in about 1 s) and gets hundreds of steps. Measured (sum
# of the steps' wall times): the default with 8 s clips and 150 image-network steps took
# 6.3 min at load 1-5 and 12 s clips with 450 steps 7.5 min at load 1, both with undertrained
# vision networks, so the default went to 14 s clips and 900 steps (11.5 min). Once training
# batches mixed clips, S reached its best validation epoch within 1500 steps and the image
# networks within 900, and more data helped more than more steps: the default now uses 20 s
# clips and 1500 S steps. Quick: 1.3-2.3 min.
# Before the torch steps were pinned to one thread (below) the default took 10.7-13.3 min and
# quick 5.7 min at load 7-9.
# torch_threads=1: on this machine two torch threads made small-batch work several times slower
# than one whenever another process held a core (same minute, load 2-5: `acq score` of the
# quick demo 24.5 s vs 4.6 s; `acq bench loop-rate` 456 ms vs 2.3 ms per V+S iteration), so the
# CPU modes pin the torch steps to one thread; the command lines show it, so a rerun by hand
# times the same.
MODES: dict[Mode, DemoParams] = {
    # <= 3 min: 42 clips of 6 s at 160x90, 48 px images, ResNet-18 at 1/4 width, a few steps.
    # 6 s is the shortest clip in which the simulated operator reliably fits a palpation (4 s
    # clips held no contact at all).
    "quick": DemoParams(
        mode="quick",
        budget_s=180.0,
        record_s=2.0,
        record_size="160x90",
        clip_s=6.0,
        sim_size="160x90",
        curate_px=48,
        image_px=48,
        backbone="resnet18",
        backbone_width=16,
        seq_len=2,
        s=TrainBudget(max_steps=30, epochs=1, batch_size=64),
        v=TrainBudget(max_steps=10, epochs=1, batch_size=16),
        vs=TrainBudget(max_steps=10, epochs=1, batch_size=16),
        rnn=TrainBudget(max_steps=5, epochs=1, batch_size=4),
        loop_iterations=50,
        loader_workers=0,
        torch_threads=1,
    ),
    # <= 15 min: 42 clips of 20 s at 320x180, 64 px images, ResNet-18 at 1/2 width.
    "default": DemoParams(
        mode="default",
        budget_s=900.0,
        record_s=5.0,
        record_size="320x180",
        clip_s=20.0,
        sim_size="320x180",
        curate_px=64,
        image_px=64,
        backbone="resnet18",
        backbone_width=32,
        seq_len=3,
        s=TrainBudget(max_steps=1500, epochs=80, batch_size=128),
        v=TrainBudget(max_steps=900, epochs=6, batch_size=32),
        vs=TrainBudget(max_steps=900, epochs=6, batch_size=32),
        rnn=TrainBudget(max_steps=40, epochs=1, batch_size=4),
        loop_iterations=200,
        loader_workers=0,
        torch_threads=1,
    ),
    # The study's sizes, for a GPU (--device cuda): hours, not minutes.
    "full": DemoParams(
        mode="full",
        budget_s=12 * 3600.0,
        record_s=120.0,
        record_size="960x540",
        clip_s=120.0,
        sim_size="960x540",
        curate_px=224,
        image_px=224,
        backbone="resnet50",
        backbone_width=64,
        seq_len=60,
        s=TrainBudget(max_steps=None, epochs=100, batch_size=None),
        v=TrainBudget(max_steps=None, epochs=100, batch_size=None),
        vs=TrainBudget(max_steps=None, epochs=100, batch_size=None),
        rnn=TrainBudget(max_steps=None, epochs=100, batch_size=None),
        loop_iterations=1000,
        loader_workers=4,
        torch_threads=None,
    ),
}


def params_for(quick: bool, full: bool, device: str) -> DemoParams:
    """The mode's parameters; ``--full`` needs CUDA, and excludes ``--quick``."""
    if device not in ("cpu", "cuda"):
        raise DemoError(f"--device {device!r}: expected cpu or cuda")
    if quick and full:
        raise DemoError("--quick and --full exclude each other")
    if full and device != "cuda":
        raise DemoError("--full runs the study's sizes (hours even on a GPU): use --device cuda")
    return MODES["full" if full else "quick" if quick else "default"]


# --------------------------------------------------------------------------------------------
# Steps


@dataclass(frozen=True)
class Step:
    """One ``acq`` command of the demo."""

    name: str
    """Marker and log name (``train-vs``)."""
    title: str
    args: tuple[str, ...]
    """Arguments after ``acq``; paths relative to the demo folder."""
    outputs: tuple[str, ...] = ()
    """Paths (relative to the demo folder) it writes: removed before it runs, needed to reuse."""
    needs: tuple[str, ...] = ()
    """Steps whose outputs it reads: when one of them runs, this one runs too."""
    env: tuple[tuple[str, str], ...] = ()
    """Environment variables set for the command (shown in front of it)."""

    @property
    def command(self) -> str:
        """The command line as a user types it in the demo folder (a POSIX shell's syntax)."""
        prefix = "".join(f"{k}={shlex.quote(v)} " for k, v in self.env)
        return prefix + shlex.join(("acq", *self.args))


def _train_args(model: str, p: DemoParams, device: str) -> tuple[str, ...]:
    b = p.budget(model)
    args = ["train", "--dataset", DATASET_DIR, "--model", model, "--out", f"{RUNS_DIR}/{model}"]
    if b.epochs is not None:
        args += ["--epochs", str(b.epochs)]
    if b.max_steps is not None:
        args += ["--max-steps", str(b.max_steps)]
    if b.batch_size is not None:
        args += ["--batch-size", str(b.batch_size)]
    if model != "s":
        args += ["--backbone", p.backbone, "--image-size", str(p.image_px)]
        if p.backbone_width != 64:
            args += ["--backbone-width", str(p.backbone_width)]
    if model == "rnn":
        args += ["--seq-len", str(p.seq_len)]
    args += ["--device", device, "--workers", str(p.loader_workers), "--quiet", "--force"]
    return tuple(args)


def _argv(line: str) -> tuple[str, ...]:
    """Split a command written on one line (its tokens never hold spaces: see the constants)."""
    return tuple(line.split())


def plan(p: DemoParams, device: str, workers: int) -> list[Step]:
    """The demo's steps in order, for mode ``p`` on ``device`` with ``workers`` processes."""
    frame_w, frame_h = p.sim_size.split("x")
    torch_env = () if p.torch_threads is None else (("OMP_NUM_THREADS", str(p.torch_threads)),)
    width = f" --backbone-width {p.backbone_width}" if p.backbone_width != 64 else ""
    steps = [
        Step(
            "record",
            "live recording (drivers + fakes on loopback)",
            _argv(
                f"record --simulated --clip {LIVE_CLIP} --duration {p.record_s:g}"
                f" --size {p.record_size} --out {LIVE_DIR} --quiet"
            ),
            outputs=(LIVE_DIR,),
        ),
        Step(
            "simulate",
            "simulate the 42 clips of the study",
            _argv(
                f"simulate --preset paper --clip-seconds {p.clip_s:g} --size {p.sim_size}"
                f" --workers {workers} --out {SESSIONS_DIR}"
            ),
            outputs=(SESSIONS_DIR,),
        ),
        Step(
            "manifest",
            "split manifest (paper preset)",
            _argv(f"manifest --sessions {SESSIONS_DIR} --preset paper -o {MANIFEST_FILE}"),
            outputs=(MANIFEST_FILE,),
            needs=("simulate",),
        ),
        Step(
            "curate",
            "curate into Parquet/PNG shards",
            _argv(
                f"curate --manifest {MANIFEST_FILE} --out {DATASET_DIR} --workers {workers}"
                f" --size {p.curate_px}"
            ),
            outputs=(DATASET_DIR,),
            needs=("manifest",),
        ),
        Step("verify", "verify the shards", _argv(f"verify {DATASET_DIR}"), needs=("curate",)),
    ]
    for m in MODELS:
        steps.append(
            Step(
                f"train-{m}",
                f"train {MODEL_TITLES[m]}",
                _train_args(m, p, device),
                outputs=(f"{RUNS_DIR}/{m}",),
                needs=("curate",),
                env=torch_env,
            )
        )
    runs = " ".join(f"{RUNS_DIR}/{m}" for m in MODELS)
    steps.append(
        Step(
            "score",
            "score (Table I, physics baseline, plots)",
            _argv(
                f"score --dataset {DATASET_DIR} {runs} --physics --device {device}"
                f" --out {SCORE_DIR}"
            ),
            outputs=(SCORE_DIR,),
            needs=("curate", *(f"train-{m}" for m in MODELS)),
            env=torch_env,
        )
    )
    steps.append(
        Step(
            "looprate",
            "online loop rate: V+S vs RNN",
            _argv(
                f"bench loop-rate --iterations {p.loop_iterations} --warmup 5"
                f" --backbone {p.backbone}"
                f" --image-size {p.image_px}{width} --frame-width {frame_w}"
                f" --frame-height {frame_h} --device {device} --json {LOOPRATE_FILE}"
            ),
            outputs=(LOOPRATE_FILE,),
            env=torch_env,
        )
    )
    return steps


# --------------------------------------------------------------------------------------------
# Reuse of finished steps


def marker_path(out_dir: Path, step: Step) -> Path:
    """``DIR/.done/STEP``: written only after the step's command exited 0."""
    return out_dir / DONE_DIR / step.name


def read_marker(out_dir: Path, step: Step) -> dict[str, Any] | None:
    """The step's marker, or ``None`` when missing or unreadable (then the step runs)."""
    path = marker_path(out_dir, step)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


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


@dataclass
class StepResult:
    """What happened to one step in this demo."""

    step: Step
    status: StepStatus = "pending"
    wall_s: float | None = None
    """This run's wall time, or the original run's for a reused step."""
    started: float | None = None
    """``time.monotonic()`` when it started (for the live elapsed time)."""
    last_line: str = ""
    log: Path | None = None


class StepRunner(Protocol):
    """Runs one step's command in ``cwd``, its output into ``log``; returns the exit code."""

    def __call__(self, step: Step, cwd: Path, log: Path, on_line: Callable[[str], None]) -> int: ...


class DemoObserver(Protocol):
    """Told about every change of the steps' state (the progress display)."""

    def update(self, results: Sequence[StepResult]) -> None: ...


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


@dataclass
class DemoResult:
    """A finished demo."""

    out_dir: Path
    params: DemoParams
    device: str
    results: list[StepResult]
    wall_s: float
    report: Path
    scores: dict[str, Any] | None = None
    looprate: dict[str, Any] | None = None
    plots: list[Path] = field(default_factory=list)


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
    """Run the whole demo into ``out_dir`` and write its report; see the module docstring.

    ``runner`` defaults to :func:`subprocess_runner`; ``workers`` (simulation and curation
    processes) to the machine's CPU count.
    """
    if out_dir.exists() and not out_dir.is_dir():
        raise DemoError(f"--out {out_dir} exists and is not a folder")
    n_workers = workers if workers is not None else max(1, os.cpu_count() or 1)
    steps = plan(params, device, n_workers)
    t0 = time.monotonic()
    results = run_steps(out_dir, steps, runner=runner or subprocess_runner, observer=observer)
    wall = time.monotonic() - t0
    scores = _read_json(out_dir / SCORE_DIR / "scores.json")
    looprate = _read_json(out_dir / LOOPRATE_FILE)
    plots = sorted((out_dir / SCORE_DIR).glob("*.png")) if (out_dir / SCORE_DIR).is_dir() else []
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
    )
    result.report.write_text(render_report(result), encoding="utf-8")
    return result


# --------------------------------------------------------------------------------------------
# The summary and the report


def _column_titles() -> Mapping[str, str]:
    try:
        from estimators.score import COLUMN_TITLES
    except ImportError:  # the table still renders with the JSON's column keys
        return {}
    return COLUMN_TITLES


def table_rows(scores: Mapping[str, Any]) -> tuple[list[str], list[list[str]]]:
    """Table I from ``scores.json``: header (``Model`` and column titles) and rows as strings."""
    columns = [str(c) for c in scores.get("columns", [])]
    titles = _column_titles()
    header = ["Model", *(titles.get(c, c) for c in columns)]
    rows: list[list[str]] = []
    for model in scores.get("models", []):
        if not isinstance(model, dict):
            continue
        cells = model.get("table", {})
        row = [str(model.get("label", "?"))]
        for c in columns:
            v = cells.get(c) if isinstance(cells, dict) else None
            row.append(f"{v:.3f}" if isinstance(v, int | float) else "")
        rows.append(row)
    return header, rows


def loop_rates(looprate: Mapping[str, Any]) -> tuple[float, float, float] | None:
    """(V+S median Hz, RNN median Hz, their ratio) from ``looprate.json``, if it has them."""
    try:
        vs = float(looprate["vs"]["median_hz"])
        rnn = float(looprate["rnn"]["median_hz"])
        ratio = float(looprate.get("ratio_vs_over_rnn", vs / rnn))
    except (KeyError, TypeError, ValueError, ZeroDivisionError):
        return None
    return vs, rnn, ratio


def _fmt_s(seconds: float | None) -> str:
    if seconds is None:
        return ""
    if seconds < 60:
        return f"{seconds:.1f} s"
    return f"{int(seconds // 60)} min {seconds % 60:04.1f} s"


def _md_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return lines


def render_report(result: DemoResult) -> str:
    """The one-page Markdown report (links relative to the demo folder)."""
    p = result.params
    now = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    lines = [
        "# forcekit demo report",
        "",
        "**All numbers on this page come from SIMULATED data** (the simulated rig: simulated "
        "force sensor, dVRK PSM and camera), not from a real robot or tissue. They show the "
        "toolkit working end to end, not the study's results.",
        "",
        f"Mode `{p.mode}` on `{result.device}`, written {now}. Clips: 42 (paper preset) of "
        f"{p.clip_s:g} s at {p.sim_size}; curated to {p.curate_px} px; networks on "
        f"{p.image_px} px images, backbone {p.backbone}"
        + (f" (width {p.backbone_width})" if p.backbone_width != 64 else "")
        + f"; RNN over {p.seq_len} steps. Live recording: {p.record_s:g} s of {LIVE_CLIP}. "
        "Test clips are scored without the frames the paper preset trims (the first 80 and "
        f"last 10, 3 s at 30 fps), so on about {max(p.clip_s - 3.0, 0.0):g} s of each.",
        "",
    ]
    if p.mode == "quick":
        lines += [
            "This is the quick demo: its short clips leave little contact in the scored frames "
            "and its networks train for a few steps, so read its table as a check that every "
            "stage runs, not as a comparison of the models.",
            "",
        ]
    lines += [
        "## Table I: force RMSE (N), mean over fx, fy, fz",
        "",
    ]
    if result.scores is not None:
        header, rows = table_rows(result.scores)
        lines += _md_table(header, rows)
    else:
        lines.append(f"(no `{SCORE_DIR}/scores.json`)")
    lines.append("")
    if result.plots:
        lines += ["## Plots", ""]
        for plot in result.plots:
            rel = plot.relative_to(result.out_dir).as_posix()
            lines.append(f"![{plot.stem}]({rel})")
            lines.append("")
    lines += ["## Online loop rate", ""]
    rates = loop_rates(result.looprate) if result.looprate is not None else None
    if rates is not None:
        vs, rnn, ratio = rates
        lines += [
            "| Model | median rate (Hz) |",
            "|---|---|",
            f"| V+S | {vs:.1f} |",
            f"| RNN | {rnn:.1f} |",
            "",
            f"V+S / RNN: **{ratio:.2f}×** (from `{LOOPRATE_FILE}`).",
        ]
        settings = result.looprate.get("settings") if result.looprate is not None else None
        ran = result.looprate.get("runtime") if result.looprate is not None else None
        if isinstance(settings, dict):
            lines += [
                "",
                "The study's online loop (camera frame to estimate), untrained weights: "
                f"{settings.get('backbone')} at {settings.get('image_size')} px, "
                f"{ran or settings.get('runtime')} on {settings.get('device')}, "
                f"{settings.get('iterations')} iterations.",
            ]
    else:
        lines.append(f"(no `{LOOPRATE_FILE}`)")
    lines += [
        "",
        "## Commands",
        "",
        f"Run in `{result.out_dir.resolve()}`; each step's output is in `{LOGS_DIR}/STEP.log`. "
        "Reused: finished in an earlier demo in this folder (its time is from then).",
        "",
        "| step | status | wall time | command |",
        "|---|---|---|---|",
    ]
    for r in result.results:
        lines.append(f"| {r.step.name} | {r.status} | {_fmt_s(r.wall_s)} | `{r.step.command}` |")
    steps_s = sum(r.wall_s or 0.0 for r in result.results)
    lines += [
        "",
        f"Total wall time of this demo: {_fmt_s(result.wall_s)}; the steps' own times "
        f"(reused ones from when they ran) add up to {_fmt_s(steps_s)}.",
        "",
    ]
    return "\n".join(lines)
