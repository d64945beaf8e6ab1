"""The demo's steps: one ``acq`` command each, with the demo folder's layout they share.

Every command runs with the demo folder as its working directory and paths relative to it, so
the report can list the exact commands and a user can rerun any of them by hand from there.
"""

from __future__ import annotations

import shlex
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from cli.demo.findings import S_NO_FORCE, S_NO_KINEMATICS
from cli.demo.modes import MODEL_TITLES, MODELS, DemoParams
from schemas.split_rules import split_preset

#: The live recording's clip (the study's first reference clip).
LIVE_CLIP = "C_M1_T1_01"
#: The preset of both ``acq simulate`` and ``acq manifest``: the study's split.
PRESET = "paper"
#: Folder names and files in DIR (relative: commands run with DIR as working directory).
LIVE_DIR = "sessions-live"
SESSIONS_DIR = "sessions"
MANIFEST_FILE = "manifest.json"
DATASET_DIR = "dataset"
DATASET_REPORT_FILE = "dataset-report.html"
RUNS_DIR = "runs"
SCORE_DIR = "score"
LOOPRATE_FILE = "looprate.json"
REPORT_FILE = "report.md"
LOGS_DIR = "logs"
DONE_DIR = ".done"

StepStatus = Literal["pending", "running", "reused", "done", "failed"]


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


@dataclass(frozen=True)
class TrainRun:
    """One ``acq train`` of the demo: a Table I model, S with an ablation, or S with a seed."""

    name: str
    """Its folder in ``runs/`` and its step's suffix (``vs``, ``s-noforce``, ``s-seed1``)."""
    model: str
    title: str
    """Its Table I row (``acq score`` labels an ablation the same way)."""
    ablate: str | None = None
    """``acq train --ablate`` group: ``kinematic`` or ``force``."""
    seed: int = 0

    @property
    def run_dir(self) -> str:
        """The run folder, relative to the demo folder."""
        return f"{RUNS_DIR}/{self.name}"


#: The study's ablation of S: (``--ablate`` group, run name, Table I row).
ABLATIONS: tuple[tuple[str, str, str], ...] = (
    ("kinematic", "s-nokin", S_NO_KINEMATICS),
    ("force", "s-noforce", S_NO_FORCE),
)


def train_runs(p: DemoParams) -> list[TrainRun]:
    """Every network the demo trains, in Table I's order: the four models, S without each
    feature group, then S with seeds 1 … ``p.s_seeds - 1`` (seed 0 is the first S)."""
    runs = [TrainRun(m, m, MODEL_TITLES[m]) for m in MODELS]
    runs += [TrainRun(name, "s", title, ablate=group) for group, name, title in ABLATIONS]
    runs += [
        TrainRun(f"s-seed{k}", "s", f"{MODEL_TITLES['s']} (seed {k})", seed=k)
        for k in range(1, p.s_seeds)
    ]
    return runs


def _train_args(run: TrainRun, p: DemoParams, device: str) -> tuple[str, ...]:
    model = run.model
    b = p.budget(model)
    args = ["train", "--dataset", DATASET_DIR, "--model", model, "--out", run.run_dir]
    if run.ablate is not None:
        args += ["--ablate", run.ablate]
    if run.seed != 0:
        args += ["--seed", str(run.seed)]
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


def plan_steps(p: DemoParams, device: str, workers: int) -> list[Step]:
    """The demo's steps in order, for mode ``p`` on ``device`` with ``workers`` processes.

    ``record`` (drivers and fakes on loopback), ``simulate`` (the preset's clips), ``manifest``,
    ``curate``, ``verify``, ``dataset-report`` (the curator's HTML page), ``train-RUN`` for each
    of :func:`train_runs` (``train-s`` … ``train-rnn``, the ablations ``train-s-nokin`` and
    ``train-s-noforce``, the seeds ``train-s-seed1`` …), ``score`` (Table I with every run, the
    physics baseline, plots) and ``looprate`` (the online loop rate of V+S against the RNN).
    """
    frame_w, frame_h = p.sim_size.split("x")
    torch_env = () if p.torch_threads is None else (("OMP_NUM_THREADS", str(p.torch_threads)),)
    width = f" --backbone-width {p.backbone_width}" if p.backbone_width != 64 else ""
    n_clips = split_preset(PRESET).total_clips()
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
            f"simulate the {n_clips} clips of the study",
            _argv(
                f"simulate --preset {PRESET} --clip-seconds {p.clip_s:g} --size {p.sim_size}"
                f" --workers {workers} --out {SESSIONS_DIR}"
            ),
            outputs=(SESSIONS_DIR,),
        ),
        Step(
            "manifest",
            f"split manifest ({PRESET} preset)",
            _argv(f"manifest --sessions {SESSIONS_DIR} --preset {PRESET} -o {MANIFEST_FILE}"),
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
        Step(
            "dataset-report",
            "dataset report page",
            _argv(f"report {DATASET_DIR} --sessions {SESSIONS_DIR} --out {DATASET_REPORT_FILE}"),
            outputs=(DATASET_REPORT_FILE,),
            needs=("curate",),
        ),
    ]
    runs = train_runs(p)
    for run in runs:
        steps.append(
            Step(
                f"train-{run.name}",
                f"train {run.title}",
                _train_args(run, p, device),
                outputs=(run.run_dir,),
                needs=("curate",),
                env=torch_env,
            )
        )
    run_dirs = " ".join(run.run_dir for run in runs)
    steps.append(
        Step(
            "score",
            "score (Table I, physics baseline, plots)",
            _argv(
                f"score --dataset {DATASET_DIR} {run_dirs} --physics --device {device}"
                f" --out {SCORE_DIR}"
            ),
            outputs=(SCORE_DIR,),
            needs=("curate", *(f"train-{run.name}" for run in runs)),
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
