"""The live estimate panel shown under the recorder's table (rich): estimate beside the
sensor's reading, the running error, frames estimated and skipped, latency."""

from __future__ import annotations

from rich.console import RenderableType
from rich.table import Table

from cli.live.engine import LiveEstimator


def _vec(v: object) -> str:
    if v is None:
        return "-"
    return "  ".join(f"{float(x):+7.3f}" for x in v)  # type: ignore[attr-defined]


def render_estimate(est: LiveEstimator) -> RenderableType:
    """One small table: force (N) estimated and measured, RMSE per axis, counters."""
    table = Table(title=f"estimating ({est.model}, {est.runtime})", title_justify="left")
    table.add_column("")
    table.add_column("fx fy fz (N)", justify="right")
    errors = est.errors
    table.add_row("estimate", _vec(errors.last_estimate_n))
    table.add_row("sensor", _vec(errors.last_sensor_n))
    table.add_row("RMSE", _vec(errors.rmse_n))
    p50, p99 = est.latency_percentiles_s()
    lat = "-" if p50 is None or p99 is None else f"p50 {p50 * 1e3:.1f} ms, p99 {p99 * 1e3:.1f} ms"
    table.add_row("frames", f"{est.estimated}/{est.frames} estimated, {est.skipped} skipped; {lat}")
    if est.failure is not None:
        table.add_row("error", est.failure, style="bold red")
    return table
