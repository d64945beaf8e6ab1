"""What ``acq inspect`` tells of a session file: per topic counts, rates, gaps and spans."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from schemas.session import SessionInfo, SimulationTruth
from schemas.topics import TOPIC_SPECS
from sessions.reader import SessionReader
from sessions.salvage import SalvageReport


@dataclass(frozen=True)
class TopicStats:
    """One topic's timing, from its messages' log times (host receive time)."""

    topic: str
    schema_name: str
    count: int
    span_s: float
    mean_rate_hz: float
    longest_gap_s: float
    nominal_rate_hz: float | None


@dataclass(frozen=True)
class SessionSummary:
    """Everything ``acq inspect`` prints."""

    path: Path
    size_bytes: int
    info: SessionInfo
    simulation: SimulationTruth | None
    attachments: dict[str, int]
    """Attachment name → size in bytes."""
    topics: list[TopicStats]
    salvage: SalvageReport | None


def topic_stats(topic: str, schema_name: str, log_time_ns: np.ndarray) -> TopicStats:
    """Count, span, mean rate ((n − 1) / span) and longest gap of one topic's log times."""
    times = np.sort(log_time_ns.astype(np.int64))
    n = len(times)
    span = float(times[-1] - times[0]) / 1e9 if n > 1 else 0.0
    gap = float(np.max(np.diff(times))) / 1e9 if n > 1 else 0.0
    rate = (n - 1) / span if span > 0 else 0.0
    spec = TOPIC_SPECS.get(topic)
    return TopicStats(topic, schema_name, n, span, rate, gap, spec.rate_hz if spec else None)


def summarize_session(path: Path, *, strict: bool = False) -> SessionSummary:
    """Read ``path`` once and summarise it (a damaged file is salvaged unless ``strict``)."""
    with SessionReader(path, strict=strict) as reader:
        times: dict[str, list[int]] = {}
        schemas: dict[str, str] = {}
        for msg in reader.iter_raw():
            times.setdefault(msg.topic, []).append(msg.log_time_ns)
            schemas[msg.topic] = msg.schema_name
        stats = [
            topic_stats(t, schemas[t], np.asarray(v, dtype=np.int64))
            for t, v in sorted(times.items())
        ]
        return SessionSummary(
            path=path,
            size_bytes=path.stat().st_size,
            info=reader.info,
            simulation=reader.simulation,
            attachments={k: len(v) for k, v in reader.attachments.items()},
            topics=stats,
            salvage=reader.salvage,
        )
