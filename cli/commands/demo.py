"""``acq demo``: the whole study end to end on the simulated rig, with one progress display."""

from __future__ import annotations

import re
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console, Group, RenderableType
from rich.live import Live
from rich.table import Table
from rich.text import Text

from cli import logs
from cli.demo import (
    DemoError,
    DemoResult,
    StepFailedError,
    StepResult,
    loop_rates,
    params_for,
    run_demo,
    table_rows,
)
from cli.errors import fail

_STATUS_STYLE = {
    "pending": ("·", "dim"),
    "running": ("▶", "bold yellow"),
    "reused": ("↺", "cyan"),
    "done": ("✔", "green"),
    "failed": ("✘", "bold red"),
}


class _Display:
    """The step list (status, elapsed per step) and the running step's last log line."""

    def __init__(self) -> None:
        self.results: list[StepResult] = []
        self.t0 = time.monotonic()
        self.t_end: float | None = None

    def update(self, results: Sequence[StepResult]) -> None:
        self.results = list(results)

    def __rich__(self) -> RenderableType:
        table = Table(show_header=False, box=None, padding=(0, 1))
        table.add_column(width=1)
        table.add_column()
        table.add_column(justify="right")
        table.add_column(style="dim")
        current = ""
        for r in self.results:
            mark, style = _STATUS_STYLE[r.status]
            wall = r.wall_s
            if r.status == "running" and r.started is not None:
                wall = time.monotonic() - r.started
                current = r.last_line
            elapsed = "" if wall is None else f"{wall:6.1f} s"
            note = "reused" if r.status == "reused" else ""
            table.add_row(Text(mark, style=style), Text(r.step.title, style=style), elapsed, note)
        if self.results and all(r.status in ("done", "reused") for r in self.results):
            self.t_end = self.t_end or time.monotonic()
        total = Text(f"elapsed {(self.t_end or time.monotonic()) - self.t0:.0f} s", style="bold")
        parts: list[RenderableType] = [table, total]
        if current:
            parts.append(Text(f"  {current[:150]}", style="dim", no_wrap=True, overflow="crop"))
        return Group(*parts)


#: The clock at the start of a child's plain log line (the demo's own line has one).
_CLOCK = re.compile(r"^\d{1,2}:\d\d:\d\d ")


class _Lines:
    """The demo's progress without a terminal: a line when a step starts, ends or is reused,
    and the running step's newest output line every few seconds (``cli.logs``)."""

    def __init__(self, progress: logs.Progress) -> None:
        self.progress = progress
        self.seen: dict[str, str] = {}
        self.last_emit = 0.0
        self.last_line = ""

    def update(self, results: Sequence[StepResult]) -> None:
        p = self.progress
        if p.total is None:
            p.set_total(len(results))
            p.info(f"{len(results)} steps; each step's output in its logs/STEP.log")
        for k, r in enumerate(results, 1):
            name = r.step.name
            before = self.seen.get(name, "pending")
            self.seen[name] = r.status
            if r.status == before:
                if r.status == "running" and r.last_line != self.last_line:
                    now = time.monotonic()
                    if now - self.last_emit >= p.every_s:
                        self.last_emit, self.last_line = now, r.last_line
                        wall = now - (r.started or now)
                        line = _CLOCK.sub("", r.last_line, count=1)[:200]
                        p.info(f"  {name} ({wall:.0f} s): {line}", step=name)
                continue
            if r.status == "running":
                self.last_emit = time.monotonic()
                p.info(f"step {k}/{len(results)} {name}: {r.step.title}: $ {r.step.command}")
            elif r.status == "done":
                p.step(name, detail=f"done in {r.wall_s or 0.0:.1f} s", wall_s=r.wall_s)
            elif r.status == "reused":
                took = "" if r.wall_s is None else f" (took {r.wall_s:.1f} s)"
                p.step(name, detail=f"reused{took}", reused=True)
            elif r.status == "failed":
                p.warning(f"step {name} failed after {r.wall_s or 0.0:.1f} s; log {r.log}")


def _summary(console: Console, result: DemoResult) -> None:
    if result.scores is not None:
        wide = console if console.width >= 160 else Console(width=160)
        header, rows = table_rows(result.scores)
        table = Table(title="Table I: force RMSE (N), mean over fx fy fz — SIMULATED data")
        for i, h in enumerate(header):
            table.add_column(h, justify="left" if i == 0 else "right")
        for row in rows:
            table.add_row(*row)
        wide.print(table)
    rates = loop_rates(result.looprate) if result.looprate is not None else None
    if rates is not None:
        vs, rnn, ratio = rates
        console.print(f"online loop rate: V+S {vs:.1f} Hz, RNN {rnn:.1f} Hz, ratio {ratio:.2f}")
    reused = sum(r.status == "reused" for r in result.results)
    note = f" ({reused} step(s) reused)" if reused else ""
    console.print(f"wall time: {result.wall_s:.1f} s{note}")
    if result.wall_s > result.params.budget_s:
        console.print(
            f"[yellow]note: over the {result.params.mode} budget of "
            f"{result.params.budget_s:.0f} s (a loaded machine?)[/yellow]"
        )
    console.print(f"report: {result.report}")


def demo(
    out: Annotated[Path, typer.Option("--out", "-o", help="Folder for every step's output.")] = (
        Path("demo")
    ),
    quick: Annotated[
        bool, typer.Option("--quick", help="A smaller demo: at most 3 minutes on 2 cores.")
    ] = False,
    full: Annotated[
        bool,
        typer.Option(
            "--full",
            help="The study's sizes: 960x540, 120 s clips, ResNet-50, 100 epochs (needs cuda).",
        ),
    ] = False,
    device: Annotated[str, typer.Option(help="cpu or cuda for training and scoring.")] = "cpu",
) -> None:
    """Run the whole study end to end on the simulated rig and write a one-page report.

    Live recording through the drivers and fakes, the paper preset's simulated clips,
    manifest, curation, verification, training S, V, V+S and the RNN, scoring with the physics
    baseline and the dVRK's estimate, and the online loop rate. Every step's output stays in
    --out; running the demo again with the same --out reuses the steps that finished. Default:
    at most 15 minutes on a 2-core CPU.

    Example: acq demo --out demo/ --quick
    """
    try:
        params = params_for(quick, full, device)
    except DemoError as exc:
        raise fail(str(exc)) from exc
    console = Console()
    try:
        if logs.live():
            display = _Display()
            with Live(display, console=console, refresh_per_second=4, transient=False):
                result = run_demo(out, params, device, observer=display)
        else:
            with logs.Progress("demo", "steps") as progress:
                progress.info(f"demo ({params.mode}) into {out}, device {device}")
                result = run_demo(out, params, device, observer=_Lines(progress))
    except StepFailedError as exc:
        console.print(f"[bold red]step {exc.step.name} failed[/bold red] (exit {exc.returncode})")
        console.print(f"  command: {exc.step.command}")
        console.print(f"  log: {exc.log}")
        console.print(Text(exc.tail))
        code = exc.returncode if 0 < exc.returncode < 256 else 1
        raise typer.Exit(code) from exc
    except DemoError as exc:
        raise fail(str(exc)) from exc
    _summary(console, result)


def register(app: typer.Typer) -> None:
    """Add ``demo`` to ``app``."""
    app.command("demo")(demo)
