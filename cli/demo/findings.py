"""The study's findings, each checked against the demo's own Table I.

Each finding is a small pure function of a :class:`ScoreTable` (Table I's cells by row) and
returns a :class:`Finding`: the study's claim, the comparisons behind it with their numbers, and
whether it reproduced. A comparison's *margin* is the difference in the claim's favour (N for
RMSE, Hz for loop rates); its *spread* is the run-to-run spread of the same statistic, measured
as the range (max - min) over the S runs trained with different seeds. S is the only network
the demo trains several times (it is cheap), so its spread stands for every network's.

Outcomes: ``holds`` (margin above the spread), ``does not hold`` (margin below minus the
spread), ``within spread`` (the difference, either way, is no larger than the run-to-run spread:
this table can neither confirm nor refute the claim), ``not checked`` (a row or cell is missing).
Rendering is :mod:`cli.demo.report`'s business; nothing here formats Markdown.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Literal

#: A Table I row: column key (``C``, ``mean``, ``unseen_material`` …) to RMSE (N) or blank.
Row = Mapping[str, float | None]

#: Row names as ``acq score`` labels them (checked against ``estimators.score`` in the tests).
S, V, VS, RNN, PHYSICS = "S", "V", "V+S", "RNN", "physics"
S_NO_KINEMATICS, S_NO_FORCE = "S (no kinematics)", "S (no force)"
#: The five estimators of the study's comparison (the dVRK's own estimate and ablations aside).
ESTIMATORS: tuple[str, ...] = (S, V, VS, RNN, PHYSICS)

#: Table I column keys (as in ``scores.json``).
MEAN = "mean"
UNSEEN_MATERIAL = "unseen_material"
UNSEEN_TOOL = "unseen_tool"
COLUMN_NAMES: dict[str, str] = {
    MEAN: "mean over configurations",
    UNSEEN_MATERIAL: "unseen material",
    UNSEEN_TOOL: "unseen tool",
}


class Outcome(StrEnum):
    """What the demo's table says about a claim."""

    HOLDS = "holds"
    FAILS = "does not hold"
    WITHIN = "within spread"
    MISSING = "not checked"


@dataclass(frozen=True)
class ScoreTable:
    """Table I as numbers: the rows by name, and S's row of every seed (the main run's too)."""

    rows: Mapping[str, Row]
    s_seeds: Sequence[Row] = ()

    def cell(self, row: str, column: str) -> float | None:
        """RMSE (N) of ``row`` in ``column``; None where the row or the cell is missing."""
        values = self.rows.get(row)
        return None if values is None else values.get(column)


#: A statistic of one row (N): a column, or a difference of columns; None where undefined.
Statistic = Callable[[Row], float | None]


@dataclass(frozen=True)
class Comparison:
    """One measured comparison behind a finding."""

    text: str
    """The numbers compared, in words (``V+S 0.215 N; next best S 0.228 N``)."""
    margin: float | None
    """Difference in the claim's favour (N or Hz); None when a number is missing."""
    spread: float | None = None
    """Run-to-run spread of the same statistic (same unit); None when not measured."""
    unit: str = "N"

    @property
    def outcome(self) -> Outcome:
        """``within spread`` wins over the margin's sign: the spread says the sign is noise."""
        if self.margin is None:
            return Outcome.MISSING
        if self.spread is not None and abs(self.margin) <= self.spread:
            return Outcome.WITHIN
        return Outcome.HOLDS if self.margin > 0 else Outcome.FAILS


@dataclass(frozen=True)
class Finding:
    """One of the study's findings and what this table makes of it."""

    number: int
    claim: str
    comparisons: tuple[Comparison, ...]
    seeds: int = 0
    """How many S runs the spreads come from (0 or 1: no spread measured)."""
    notes: tuple[str, ...] = field(default=())

    @property
    def outcome(self) -> Outcome:
        """The weakest of its comparisons: any miss, then any failure, then any within spread."""
        outcomes = {c.outcome for c in self.comparisons}
        for o in (Outcome.MISSING, Outcome.FAILS, Outcome.WITHIN):
            if o in outcomes:
                return o
        return Outcome.HOLDS if outcomes else Outcome.MISSING


# --------------------------------------------------------------------------------------------
# Statistics and their spread


def column(name: str) -> Statistic:
    """The statistic that reads one column of a row."""

    def read(row: Row) -> float | None:
        return row.get(name)

    return read


def rise(to: str, base: str = MEAN) -> Statistic:
    """How much a row's RMSE grows from ``base`` to ``to`` (N; negative when it falls)."""

    def diff(row: Row) -> float | None:
        a, b = row.get(to), row.get(base)
        return None if a is None or b is None else a - b

    return diff


def spread(table: ScoreTable, stat: Statistic) -> float | None:
    """Range (max - min) of ``stat`` over S's seeds; None with fewer than two values."""
    values = [v for v in (stat(r) for r in table.s_seeds) if v is not None]
    return max(values) - min(values) if len(values) >= 2 else None


def _fmt(value: float, unit: str = "N", signed: bool = False) -> str:
    if unit != "N":
        return f"{value:.1f} {unit}"
    return f"{value:+.3f} N" if signed else f"{value:.3f} N"


def _values(table: ScoreTable, stat: Statistic, names: Sequence[str]) -> dict[str, float]:
    out: dict[str, float] = {}
    for name in names:
        row = table.rows.get(name)
        value = None if row is None else stat(row)
        if value is not None:
            out[name] = value
    return out


#: What a comparison claims of a row's statistic among the others, and its runner-up's name.
Rank = Literal["lowest", "highest", "not highest"]
_RUNNER_UP: dict[Rank, str] = {
    "lowest": "next best",
    "highest": "next worst",
    "not highest": "worst",
}


def extreme(
    table: ScoreTable,
    name: str,
    stat: Statistic,
    label: str,
    rank: Rank = "lowest",
    *,
    among: Sequence[str] = ESTIMATORS,
    signed: bool = False,
) -> Comparison:
    """``name``'s ``stat`` is the lowest, the highest, or not the highest of ``among``; the
    margin is to the runner-up (the lowest other, else the highest other).

    ``signed`` shows the values with their sign (for a statistic that is a difference)."""
    values = _values(table, stat, among)
    missing = [n for n in among if n not in values]
    if missing:
        return Comparison(f"{label}: no value for {', '.join(missing)}", None)
    others = {n: v for n, v in values.items() if n != name}
    if name not in values or not others:
        return Comparison(f"{label}: nothing to compare {name} with", None)
    pick = min if rank == "lowest" else max
    runner = pick(others, key=lambda n: others[n])
    margin = others[runner] - values[name]
    if rank == "highest":
        margin = -margin
    return Comparison(
        f"{label}: {name} {_fmt(values[name], signed=signed)}; "
        f"{_RUNNER_UP[rank]} {runner} {_fmt(others[runner], signed=signed)}",
        margin,
        spread(table, stat),
    )


# --------------------------------------------------------------------------------------------
# The study's findings


def _finding(
    number: int,
    claim: str,
    table: ScoreTable,
    *comparisons: Comparison,
    notes: tuple[str, ...] = (),
) -> Finding:
    return Finding(number, claim, tuple(comparisons), seeds=len(table.s_seeds), notes=notes)


def vs_best_mean(table: ScoreTable) -> Finding:
    """(1) V+S has the lowest mean RMSE over the configurations."""
    return _finding(
        1,
        "V+S has the best mean over configurations",
        table,
        extreme(table, VS, column(MEAN), COLUMN_NAMES[MEAN]),
    )


def s_best_unseen_material(table: ScoreTable) -> Finding:
    """(2) S has the lowest RMSE on the unseen material."""
    return _finding(
        2,
        "S is best on the unseen material",
        table,
        extreme(table, S, column(UNSEEN_MATERIAL), COLUMN_NAMES[UNSEEN_MATERIAL]),
    )


def v_fails_unseen_material(table: ScoreTable) -> Finding:
    """(3) V degrades most on the unseen material: its RMSE there rises above its mean over the
    configurations by more than any other estimator's."""
    base, unseen = table.cell(V, MEAN), table.cell(V, UNSEEN_MATERIAL)
    notes: tuple[str, ...] = ()
    if base is not None and unseen is not None and base > 0:
        notes = (
            f"V: {_fmt(base)} over configurations, {_fmt(unseen)} on the unseen material "
            f"(×{unseen / base:.2f})",
        )
    return _finding(
        3,
        "V fails on the unseen material",
        table,
        extreme(
            table,
            V,
            rise(UNSEEN_MATERIAL),
            "rise from the mean over configurations to the unseen material",
            "highest",
            signed=True,
        ),
        notes=notes,
    )


def vs_best_unseen_tool(table: ScoreTable) -> Finding:
    """(4) V+S has the lowest RMSE on the unseen tool."""
    return _finding(
        4,
        "V+S is best on the unseen tool",
        table,
        extreme(table, VS, column(UNSEEN_TOOL), COLUMN_NAMES[UNSEEN_TOOL]),
    )


def physics_worst_except_unseen_material(table: ScoreTable) -> Finding:
    """(5) The physics-based model has the highest RMSE of the five estimators on the mean over
    configurations and on the unseen tool, and not on the unseen material."""
    return _finding(
        5,
        "the physics-based model is worst except on the unseen material",
        table,
        extreme(table, PHYSICS, column(MEAN), COLUMN_NAMES[MEAN], "highest"),
        extreme(table, PHYSICS, column(UNSEEN_TOOL), COLUMN_NAMES[UNSEEN_TOOL], "highest"),
        extreme(
            table, PHYSICS, column(UNSEEN_MATERIAL), COLUMN_NAMES[UNSEEN_MATERIAL], "not highest"
        ),
    )


def force_ablation_hurts_more(table: ScoreTable) -> Finding:
    """(6) S without its force features has a higher mean RMSE than S without its kinematic
    features (each against the full S's)."""
    claim = "removing the force features hurts S more than removing the kinematic ones"
    full, no_force, no_kin = (table.cell(n, MEAN) for n in (S, S_NO_FORCE, S_NO_KINEMATICS))
    if full is None or no_force is None or no_kin is None:
        cells = ((S, full), (S_NO_FORCE, no_force), (S_NO_KINEMATICS, no_kin))
        missing = ", ".join(n for n, v in cells if v is None)
        return _finding(6, claim, table, Comparison(f"no mean for {missing}", None))
    text = (
        f"{COLUMN_NAMES[MEAN]}: S {_fmt(full)}; without force {_fmt(no_force)} "
        f"({no_force - full:+.3f} N); without kinematics {_fmt(no_kin)} ({no_kin - full:+.3f} N)"
    )
    return _finding(
        6, claim, table, Comparison(text, no_force - no_kin, spread(table, column(MEAN)))
    )


def vs_loop_faster(rates_hz: tuple[float, float] | None) -> Finding:
    """(7) The V+S online loop runs at a higher median rate than the RNN's.

    ``rates_hz``: (V+S, RNN) median loop rates (Hz) of one benchmark run; no run-to-run spread
    is measured for them.
    """
    claim = "the V+S loop is faster than the RNN's"
    if rates_hz is None:
        return Finding(7, claim, (Comparison("no loop rates", None, unit="Hz"),))
    vs, rnn = rates_hz
    ratio = f" (×{vs / rnn:.2f})" if rnn > 0 else ""
    text = f"median loop rate: V+S {_fmt(vs, 'Hz')}; RNN {_fmt(rnn, 'Hz')}{ratio}"
    return Finding(7, claim, (Comparison(text, vs - rnn, unit="Hz"),))


def study_findings(table: ScoreTable, rates_hz: tuple[float, float] | None) -> list[Finding]:
    """All seven findings, in the study's order."""
    return [
        vs_best_mean(table),
        s_best_unseen_material(table),
        v_fails_unseen_material(table),
        vs_best_unseen_tool(table),
        physics_worst_except_unseen_material(table),
        force_ablation_hurts_more(table),
        vs_loop_faster(rates_hz),
    ]
