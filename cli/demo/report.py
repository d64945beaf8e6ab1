"""The demo's results: Table I and the loop rates read back from the steps' files, the
study's findings checked against them (:mod:`cli.demo.findings`), and the one-page Markdown
report.

The report takes the number of clips and the test trims from the split preset the demo ran
(``schemas.split_rules``), so it states what the manifest step actually did.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path, PurePosixPath
from typing import Any

from cli.demo.findings import (
    Comparison,
    Finding,
    Outcome,
    Row,
    ScoreTable,
    column,
    spread,
    study_findings,
)
from cli.demo.modes import MODEL_TITLES, DemoParams
from cli.demo.plan import (
    DATASET_REPORT_FILE,
    LIVE_CLIP,
    LOGS_DIR,
    LOOPRATE_FILE,
    PRESET,
    SCORE_DIR,
    StepResult,
    TrainRun,
    train_runs,
)
from schemas import topics
from schemas.manifest import Split
from schemas.split_rules import split_preset

#: The splits the demo scores (their trims shorten what is scored of each clip).
_TEST_SPLITS = (Split.TEST_SEEN, Split.TEST_UNSEEN)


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
    dataset_report: Path | None = None
    """The dataset's HTML page (``acq report``), when the demo wrote one."""


def _column_titles() -> Mapping[str, str]:
    try:
        from estimators.score_table import COLUMN_TITLES
    except ImportError:  # the table still renders with the JSON's column keys
        return {}
    return COLUMN_TITLES


def _cells(model: Mapping[str, Any], columns: Sequence[str]) -> dict[str, float | None]:
    table = model.get("table", {})
    cells: dict[str, float | None] = {}
    for c in columns:
        v = table.get(c) if isinstance(table, dict) else None
        cells[c] = float(v) if isinstance(v, int | float) else None
    return cells


def titled_rows(
    scores: Mapping[str, Any], runs: Sequence[TrainRun] = ()
) -> list[tuple[str, TrainRun | None, dict[str, float | None]]]:
    """Every row of ``scores.json``: its title, the demo run behind it, and its cells (N).

    ``acq score`` writes one row per run directory in the order of its ``runs`` list (then the
    physics baseline and the dVRK's estimate), so row ``i`` is run ``runs[i]``: such a row takes
    that run's title (``S (seed 1)``, where ``acq score`` repeats ``S``), provided its label is
    the one ``acq score`` gives that run. Any other row keeps its label.
    """
    columns = [str(c) for c in scores.get("columns", [])]
    by_dir = {PurePosixPath(r.run_dir): r for r in runs}
    listed = scores.get("runs", [])
    run_of = [by_dir.get(PurePosixPath(str(d))) for d in listed] if isinstance(listed, list) else []
    out: list[tuple[str, TrainRun | None, dict[str, float | None]]] = []
    for i, model in enumerate(m for m in scores.get("models", []) if isinstance(m, dict)):
        label = str(model.get("label", "?"))
        run = run_of[i] if i < len(run_of) else None
        if run is not None and not _labels_run(label, run):
            run = None
        out.append((run.title if run is not None else label, run, _cells(model, columns)))
    return out


def _labels_run(label: str, run: TrainRun) -> bool:
    """``label`` is what ``acq score`` calls ``run``'s row: its model's title, with the
    ablation if any (``S (no force)``), and a ``#k`` suffix where a label repeats."""
    expected = run.title if run.seed == 0 else MODEL_TITLES[run.model]
    return label.split(" #", maxsplit=1)[0] == expected


def _is_seed(run: TrainRun | None) -> bool:
    return run is not None and run.seed != 0


def _is_s(run: TrainRun | None) -> bool:
    return run is not None and run.model == "s" and run.ablate is None


def _format_rows(
    rows: Sequence[tuple[str, Mapping[str, float | None]]], columns: Sequence[str]
) -> list[list[str]]:
    out: list[list[str]] = []
    for title, cells in rows:
        values = (cells.get(c) for c in columns)
        out.append([title, *("" if v is None else f"{v:.3f}" for v in values)])
    return out


def table_rows(
    scores: Mapping[str, Any], runs: Sequence[TrainRun] = ()
) -> tuple[list[str], list[list[str]]]:
    """Table I from ``scores.json``: header (``Model`` and column titles) and rows as strings,
    without the extra seeds of S (:func:`seed_rows`)."""
    columns = [str(c) for c in scores.get("columns", [])]
    titles = _column_titles()
    header = ["Model", *(titles.get(c, c) for c in columns)]
    kept = [(t, cells) for t, run, cells in titled_rows(scores, runs) if not _is_seed(run)]
    return header, _format_rows(kept, columns)


def seed_rows(
    scores: Mapping[str, Any], runs: Sequence[TrainRun]
) -> tuple[list[str], list[list[str]]]:
    """S over its seeds (seed 0 is Table I's S), and their range per column: the run-to-run
    spread. No rows when fewer than two seeds were scored."""
    columns = [str(c) for c in scores.get("columns", [])]
    titles = _column_titles()
    header = ["S run", *(titles.get(c, c) for c in columns)]
    seeds = [
        (t if _is_seed(run) else f"{t} (seed 0)", cells)
        for t, run, cells in titled_rows(scores, runs)
        if _is_s(run)
    ]
    if len(seeds) < 2:
        return header, []
    over_seeds = ScoreTable(rows={}, s_seeds=tuple(cells for _, cells in seeds))
    ranges = {c: spread(over_seeds, column(c)) for c in columns}
    return header, _format_rows([*seeds, ("range (max − min)", ranges)], columns)


def score_table(scores: Mapping[str, Any], runs: Sequence[TrainRun] = ()) -> ScoreTable:
    """The findings' view of ``scores.json``: rows by title, and S's row of every seed."""
    rows: dict[str, Row] = {}
    seeds: list[Row] = []
    for title, run, cells in titled_rows(scores, runs):
        if _is_s(run):
            seeds.append(cells)
        if not _is_seed(run):
            rows.setdefault(title, cells)
    return ScoreTable(rows=rows, s_seeds=tuple(seeds))


def loop_rates(looprate: Mapping[str, Any]) -> tuple[float, float, float] | None:
    """(V+S median Hz, RNN median Hz, their ratio) from ``looprate.json``, if it has them."""
    try:
        vs = float(looprate["vs"]["median_hz"])
        rnn = float(looprate["rnn"]["median_hz"])
        ratio = float(looprate.get("ratio_vs_over_rnn", vs / rnn))
    except (KeyError, TypeError, ValueError, ZeroDivisionError):
        return None
    return vs, rnn, ratio


def trim_sentence(clip_s: float) -> str:
    """What the preset's test trims leave of a ``clip_s``-second clip, in one sentence.

    Frames become seconds at the camera's nominal rate (``schemas.topics``).
    """
    rules = split_preset(PRESET)
    fps = topics.TOPIC_SPECS[topics.CAMERA_IMAGE].rate_hz
    trims = {(rules.trim(s).head_frames, rules.trim(s).tail_frames) for s in _TEST_SPLITS}
    if trims == {(0, 0)}:
        return f"Test clips are scored whole ({clip_s:g} s each)."
    parts = []
    for split in _TEST_SPLITS:
        t = rules.trim(split)
        if len(trims) > 1:
            parts.append(f"{split}: the first {t.head_frames} and last {t.tail_frames}")
        elif not parts:
            parts.append(f"the first {t.head_frames} and last {t.tail_frames}")
    cut_s = max(head + tail for head, tail in trims) / fps
    up_to = "up to " if len(trims) > 1 else ""
    return (
        f"Test clips are scored without the frames the {PRESET} preset trims "
        f"({'; '.join(parts)}, {up_to}{cut_s:g} s at {fps:g} fps), so on about "
        f"{max(clip_s - cut_s, 0.0):g} s of each."
    )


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


def _looprate_lines(looprate: Mapping[str, Any] | None) -> list[str]:
    rates = loop_rates(looprate) if looprate is not None else None
    if looprate is None or rates is None:
        return [f"(no `{LOOPRATE_FILE}`)"]
    vs, rnn, ratio = rates
    lines = [
        "| Model | median rate (Hz) |",
        "|---|---|",
        f"| V+S | {vs:.1f} |",
        f"| RNN | {rnn:.1f} |",
        "",
        f"V+S / RNN: **{ratio:.2f}×** (from `{LOOPRATE_FILE}`).",
    ]
    settings = looprate.get("settings")
    ran = looprate.get("runtime")
    if isinstance(settings, dict):
        lines += [
            "",
            "The study's online loop (camera frame to estimate), untrained weights: "
            f"{settings.get('backbone')} at {settings.get('image_size')} px, "
            f"{ran or settings.get('runtime')} on {settings.get('device')}, "
            f"{settings.get('iterations')} iterations.",
        ]
    return lines


_BOXES = {Outcome.HOLDS: "[x]", Outcome.FAILS: "[ ]", Outcome.WITHIN: "[ ]", Outcome.MISSING: "[ ]"}


def _comparison_text(c: Comparison, seeds: int) -> str:
    """The comparison's numbers, its margin, and the spread it is judged against."""
    if c.margin is None:
        return c.text
    if c.unit != "N":
        return f"{c.text}; margin {c.margin:+.1f} {c.unit} (one benchmark run: no spread measured)"
    text = f"{c.text}; margin {c.margin:+.3f} N"
    if c.spread is None:
        return text + " (no run-to-run spread measured)"
    text += f", run-to-run spread {c.spread:.3f} N (range of S over {seeds} seeds)"
    return text + (": the difference is within it" if c.outcome is Outcome.WITHIN else "")


def finding_lines(finding: Finding) -> list[str]:
    """One checked Markdown line for ``finding`` (checked only when it holds), with its numbers;
    a finding of several comparisons lists each below it."""
    head = f"- {_BOXES[finding.outcome]} **({finding.number}) {finding.claim}**: "
    head += f"{finding.outcome.value}."
    notes = "".join(f" {n}." for n in finding.notes)
    if len(finding.comparisons) == 1:
        return [f"{head} {_comparison_text(finding.comparisons[0], finding.seeds)}.{notes}"]
    lines = [head + notes]
    for c in finding.comparisons:
        lines.append(f"  - {c.outcome.value}: {_comparison_text(c, finding.seeds)}.")
    return lines


def _findings_lines(result: DemoResult) -> list[str]:
    lines = ["## The study's findings, checked against this Table I", ""]
    if result.scores is None:
        return [*lines, f"(no `{SCORE_DIR}/scores.json`: nothing to check)", ""]
    runs = train_runs(result.params)
    found = study_findings(score_table(result.scores, runs), _rates(result.looprate))
    held = sum(f.outcome is Outcome.HOLDS for f in found)
    lines += [
        "Each line is computed from the tables below (RMSE in N; the loop rates in Hz) among "
        "the five estimators S, V, V+S, RNN and physics (the dVRK's own estimate aside). A box "
        "is ticked only where the finding holds by more than the run-to-run spread, which is "
        "the range of S over its seeds (the only network trained more than once here); "
        f"*within spread* means this demo can neither confirm nor refute it. {held} of "
        f"{len(found)} hold.",
        "",
    ]
    for f in found:
        lines += finding_lines(f)
    return [*lines, ""]


def _rates(looprate: Mapping[str, Any] | None) -> tuple[float, float] | None:
    rates = loop_rates(looprate) if looprate is not None else None
    return None if rates is None else (rates[0], rates[1])


def _dataset_lines(result: DemoResult) -> list[str]:
    lines = ["## The dataset", ""]
    page = result.dataset_report
    if page is None:
        return [*lines, f"(no `{DATASET_REPORT_FILE}`)", ""]
    rel = page.relative_to(result.out_dir).as_posix() if page.is_absolute() else page.as_posix()
    return [
        *lines,
        f"The curator's page on the curated dataset: [{rel}]({rel}) (`acq report`: clips per "
        "split and condition, force distributions, a trace per clip with its trims, frames "
        "with their crop box, coverage and gaps, the clock fits, the train-only statistics).",
        "",
    ]


def render_report(result: DemoResult) -> str:
    """The one-page Markdown report (links relative to the demo folder)."""
    p = result.params
    now = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    n_clips = split_preset(PRESET).total_clips()
    lines = [
        "# forcekit demo report",
        "",
        "**All numbers on this page come from SIMULATED data** (the simulated rig: simulated "
        "force sensor, dVRK PSM and camera), not from a real robot or tissue. They show the "
        "toolkit working end to end, not the study's results.",
        "",
        f"Mode `{p.mode}` on `{result.device}`, written {now}. Clips: {n_clips} ({PRESET} "
        f"preset) of {p.clip_s:g} s at {p.sim_size}; curated to {p.curate_px} px; networks on "
        f"{p.image_px} px images, backbone {p.backbone}"
        + (f" (width {p.backbone_width})" if p.backbone_width != 64 else "")
        + f"; RNN over {p.seq_len} steps. Live recording: {p.record_s:g} s of {LIVE_CLIP}. "
        + trim_sentence(p.clip_s),
        "",
    ]
    if p.mode == "quick":
        lines += [
            "This is the quick demo: its short clips leave little contact in the scored frames "
            "and its networks train for a few steps, so read its table and findings as a check "
            "that every stage runs, not as a comparison of the models.",
            "",
        ]
    runs = train_runs(p)
    lines += _dataset_lines(result)
    lines += _findings_lines(result)
    lines += ["## Table I: force RMSE (N), mean over fx, fy, fz", ""]
    if result.scores is not None:
        header, rows = table_rows(result.scores, runs)
        lines += _md_table(header, rows)
        seed_header, seeds = seed_rows(result.scores, runs)
        if seeds:
            lines += [
                "",
                f"S with {len(seeds) - 1} seeds (the first is Table I's S), and the range of "
                "each column: the run-to-run spread the findings are judged against.",
                "",
                *_md_table(seed_header, seeds),
            ]
    else:
        lines.append(f"(no `{SCORE_DIR}/scores.json`)")
    lines.append("")
    if result.plots:
        lines += ["## Plots", ""]
        for plot in result.plots:
            rel = plot.relative_to(result.out_dir).as_posix()
            lines += [f"![{plot.stem}]({rel})", ""]
    lines += ["## Online loop rate", "", *_looprate_lines(result.looprate)]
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
