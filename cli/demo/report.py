"""The demo's results: Table I and the loop rates read back from the steps' files, and the
one-page Markdown report.

The report takes the number of clips and the test trims from the split preset the demo ran
(``schemas.split_rules``), so it states what the manifest step actually did.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from cli.demo.modes import DemoParams
from cli.demo.plan import LIVE_CLIP, LOGS_DIR, LOOPRATE_FILE, PRESET, SCORE_DIR, StepResult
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
            "and its networks train for a few steps, so read its table as a check that every "
            "stage runs, not as a comparison of the models.",
            "",
        ]
    lines += ["## Table I: force RMSE (N), mean over fx, fy, fz", ""]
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
