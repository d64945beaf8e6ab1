"""``acq demo``: the whole study end to end on the simulated rig, as a chain of ``acq`` commands.

- :mod:`cli.demo.modes`: the sizes and training budgets of ``--quick``, the default and ``--full``.
- :mod:`cli.demo.plan`: the steps (record, simulate, manifest, curate, verify, the dataset's
  HTML page, train each model, S's ablations and seeds, score, loop rate), each one ``acq``
  command run in the demo folder.
- :mod:`cli.demo.runner`: runs each step as a subprocess, reusing the ones that finished.
- :mod:`cli.demo.findings`: the study's findings, each a pure function of Table I.
- :mod:`cli.demo.report`: reads the steps' results back and writes ``report.md``.
"""

from cli.demo.errors import DemoError, StepFailedError
from cli.demo.findings import Comparison, Finding, Outcome, ScoreTable, study_findings
from cli.demo.modes import MODEL_TITLES, MODELS, MODES, DemoParams, Mode, TrainBudget, params_for
from cli.demo.plan import (
    ABLATIONS,
    DATASET_DIR,
    DATASET_REPORT_FILE,
    DONE_DIR,
    LIVE_CLIP,
    LIVE_DIR,
    LOGS_DIR,
    LOOPRATE_FILE,
    MANIFEST_FILE,
    PRESET,
    REPORT_FILE,
    RUNS_DIR,
    SCORE_DIR,
    SESSIONS_DIR,
    Step,
    StepResult,
    StepStatus,
    TrainRun,
    plan_steps,
    train_runs,
)
from cli.demo.report import (
    DemoResult,
    loop_rates,
    render_report,
    score_table,
    seed_rows,
    table_rows,
)
from cli.demo.runner import DemoObserver, StepRunner, run_demo, run_steps, subprocess_runner

__all__ = [
    "ABLATIONS",
    "DATASET_DIR",
    "DATASET_REPORT_FILE",
    "DONE_DIR",
    "LIVE_CLIP",
    "LIVE_DIR",
    "LOGS_DIR",
    "LOOPRATE_FILE",
    "MANIFEST_FILE",
    "MODELS",
    "MODEL_TITLES",
    "MODES",
    "PRESET",
    "REPORT_FILE",
    "RUNS_DIR",
    "SCORE_DIR",
    "SESSIONS_DIR",
    "Comparison",
    "DemoError",
    "DemoObserver",
    "DemoParams",
    "DemoResult",
    "Finding",
    "Mode",
    "Outcome",
    "ScoreTable",
    "Step",
    "StepFailedError",
    "StepResult",
    "StepRunner",
    "StepStatus",
    "TrainBudget",
    "TrainRun",
    "loop_rates",
    "params_for",
    "plan_steps",
    "render_report",
    "run_demo",
    "run_steps",
    "score_table",
    "seed_rows",
    "study_findings",
    "subprocess_runner",
    "table_rows",
    "train_runs",
]
