"""``acq report SESSION.mcap``: one page on a recorded session.

Every stream's rate over time (messages per second in 1 s bins, against its nominal rate), the
gaps in each stream, the force sensor's trace beside the dVRK's own estimate, and camera frames
at a few times with the rig's tissue crop box. A damaged file is salvaged and the page says
how much was kept.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import numpy.typing as npt

from dataset.errors import DatasetError
from dataset.report import figures
from dataset.report.html import Page, ReportError
from dataset.report.sessions import SessionView, read_session_view
from schemas.topics import TOPIC_SPECS

F64 = npt.NDArray[np.float64]

#: Where the page's frames are taken (fractions of the frame count).
FRAME_FRACTIONS = (0.05, 0.35, 0.65, 0.95)
#: Rate bins, s.
RATE_BIN_S = 1.0
#: A gap: an interval longer than this many nominal periods (or median periods, when the
#: topic has no nominal rate), and at least ``MIN_GAP_S``.
GAP_PERIODS = 5.0
MIN_GAP_S = 0.02
#: Gaps listed per topic at most (the longest).
MAX_GAPS_LISTED = 5


def rate_series(t_s: F64, span_s: float, bin_s: float = RATE_BIN_S) -> tuple[F64, F64]:
    """Bin left edges (s) and messages per second in each bin over ``[0, span_s]``; the last
    bin is as wide as what is left of the span (so a short tail does not read as a drop)."""
    edges = np.arange(0.0, span_s, bin_s, dtype=np.float64)
    edges = np.append(edges if len(edges) else np.zeros(1), max(span_s, bin_s * 1e-3))
    counts, _ = np.histogram(t_s, bins=edges)
    widths = np.diff(edges)
    return edges[:-1], (counts / widths).astype(np.float64)


def find_gaps(t_s: F64, nominal_hz: float | None) -> list[tuple[float, float]]:
    """(start s, length s) of every interval longer than the gap threshold, longest first."""
    if len(t_s) < 2:
        return []
    d = np.diff(t_s)
    period = 1.0 / nominal_hz if nominal_hz else float(np.median(d))
    limit = max(MIN_GAP_S, GAP_PERIODS * period)
    idx = np.flatnonzero(d > limit)
    gaps = [(float(t_s[i]), float(d[i])) for i in idx]
    return sorted(gaps, key=lambda g: -g[1])


def _streams_section(page: Page, view: SessionView) -> None:
    sec = page.section("streams", "Streams and their rates")
    span = max((float(t[-1]) for t in view.log_times_s.values() if len(t)), default=0.0)
    rows, styles = [], []
    series: dict[str, tuple[F64, F64, float | None]] = {}
    for topic, t in view.log_times_s.items():
        spec = TOPIC_SPECS.get(topic)
        nominal = spec.rate_hz if spec else None
        stream_span = float(t[-1] - t[0]) if len(t) > 1 else 0.0
        mean = (len(t) - 1) / stream_span if stream_span > 0 else 0.0
        gaps = find_gaps(t, nominal)
        low = nominal is not None and mean < 0.95 * nominal
        rows.append(
            [
                topic,
                len(t),
                f"{mean:.1f}",
                f"{nominal:g}" if nominal else "-",
                f"{float(np.diff(t).max()) * 1e3:.1f}" if len(t) > 1 else "-",
                len(gaps),
            ]
        )
        styles.append(["", "", "bad" if low else "", "", "", "bad" if gaps else "ok"])
        series[topic] = (*rate_series(t, span), nominal)
    sec.table(
        ["topic", "messages", "mean rate (Hz)", "nominal (Hz)", "longest interval (ms)", "gaps"],
        rows,
        styles=styles,
    )
    sec.image(
        figures.stream_rates(series),
        f"Messages per second in {RATE_BIN_S:g} s bins over the session (host receive time); "
        "dotted: the nominal rate.",
    )


def _gaps_section(page: Page, view: SessionView) -> None:
    sec = page.section("gaps", "Gaps")
    rows = []
    for topic, t in view.log_times_s.items():
        spec = TOPIC_SPECS.get(topic)
        gaps = find_gaps(t, spec.rate_hz if spec else None)
        for start, length in gaps[:MAX_GAPS_LISTED]:
            rows.append([topic, f"{start:.3f}", f"{length * 1e3:.1f}", len(gaps)])
    if rows:
        sec.table(["topic", "at (s)", "length (ms)", "gaps in topic"], rows)
    sec.text(
        f"A gap is an interval longer than {GAP_PERIODS:g} nominal periods (and {MIN_GAP_S * 1e3:g}"
        f" ms); the {MAX_GAPS_LISTED} longest per topic are listed. "
        + ("No stream has a gap." if not rows else "")
    )


def _force_section(page: Page, view: SessionView) -> None:
    sec = page.section("force", "Force trace")
    if not len(view.force_t_s):
        sec.text("No force samples could be read.", cls="note")
        return
    sec.image(
        figures.force_trace(view.force_t_s, view.force_n, view.psm_force_t_s, view.psm_force_n),
        "The force sensor's force and the dVRK's estimate from its joint efforts, N.",
    )


def _frames_section(page: Page, view: SessionView) -> None:
    sec = page.section("frames", "Camera frames")
    if not view.frames:
        sec.text("The session holds no decodable camera frame.", cls="note")
        return
    box = view.info.rig.tissue_crop_box
    sec.images(
        (
            figures.frame_with_box(f.rgb, box, width_px=280),
            f"frame {f.position} at {f.time_s:.1f} s",
        )
        for f in view.frames
    )
    sec.text(
        f"Green: the rig's tissue crop box (x={box.x}, y={box.y}, {box.width}×{box.height} px), "
        "the region curation keeps by default."
    )


def build_session_page(path: Path) -> Page:
    """The report of one session file (see the module docstring)."""
    try:
        view = read_session_view(Path(path), FRAME_FRACTIONS)
    except DatasetError as exc:
        raise ReportError(str(exc)) from exc
    info = view.info
    span = max((float(t[-1]) for t in view.log_times_s.values() if len(t)), default=0.0)
    lead = (
        f"{view.path} · {info.clip.name} ({info.clip.condition}) · {span:.1f} s · "
        f"{view.size_bytes / 1e6:.1f} MB · operator {info.operator or '-'}"
        + (" · simulated" if info.simulated else "")
    )
    page = Page(title=f"Session report: {info.clip.name}", lead=lead)
    if view.salvage is not None or view.problems:
        sec = page.section("damage", "Damage")
        if view.salvage is not None:
            sec.text(f"The file is damaged; {view.salvage.describe()}.", cls="note")
        for problem in view.problems:
            sec.text(problem, cls="note")
    _streams_section(page, view)
    _gaps_section(page, view)
    _force_section(page, view)
    _frames_section(page, view)
    return page


def write_session_report(path: Path, out: Path) -> Path:
    """Build the session report and write it to ``out`` (atomically); returns ``out``."""
    return build_session_page(path).write(out)
