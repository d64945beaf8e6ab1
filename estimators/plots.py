"""Figures of ``acq score``: per-axis RMSE bars per condition, and a force trajectory.

Matplotlib with the Agg backend (files only, no display needed).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib as mpl
import numpy as np
import numpy.typing as npt

from schemas.conditions import TABLE_CONDITIONS
from schemas.features import FORCE_LABELS

if TYPE_CHECKING:
    from estimators.score_labels import Labels
    from estimators.score_table import ModelScore

mpl.use("Agg")

F64 = npt.NDArray[np.float64]

#: Length (s) of the trajectory window, as in the study's figure.
TRAJECTORY_WINDOW_S = 6.0


def rmse_bars(scores: Sequence[ModelScore], path: Path) -> Path:
    """Grouped bars: one panel per axis, conditions on x, one bar per model; returns ``path``."""
    import matplotlib.pyplot as plt

    conditions = [c.value for c in TABLE_CONDITIONS if any(c.value in s.conditions for s in scores)]
    fig, axes = plt.subplots(3, 1, figsize=(max(6.0, 0.9 * len(conditions) + 2), 8), sharex=True)
    x = np.arange(len(conditions))
    width = 0.8 / max(1, len(scores))
    for a, name in enumerate(FORCE_LABELS):
        ax = axes[a]
        for m, s in enumerate(scores):
            values = [
                s.conditions[c].rmse_n[a] if c in s.conditions else np.nan for c in conditions
            ]
            ax.bar(x + (m - (len(scores) - 1) / 2) * width, values, width, label=s.label)
        ax.set_ylabel(f"RMSE {name} (N)")
        ax.grid(axis="y", alpha=0.3)
    axes[-1].set_xticks(x, [c.replace("_", "\n") for c in conditions])
    axes[0].legend(ncol=min(4, max(1, len(scores))), fontsize="small")
    fig.suptitle("Per-axis RMSE per condition (per clip, averaged per condition)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def trajectory_window(labels: Labels, window_s: float = TRAJECTORY_WINDOW_S) -> F64 | None:
    """Row indices of a ``window_s`` window of one clip around its largest force.

    The clip: the first seen-configuration clip (C preferred), else the first clip; rows are
    the clip's kept (trimmed) rows.
    """
    kept = labels.kept
    clips = sorted(set(labels.clip[kept].tolist()))
    if not clips:
        return None
    preferred = [c for c in clips if c.startswith("C_M1_T1")] or clips
    rows = np.flatnonzero((labels.clip == preferred[0]) & kept)
    t = labels.timestamp_s[rows]
    peak = int(np.argmax(np.linalg.norm(labels.force_n[rows], axis=1)))
    start = max(t[0], min(t[peak] - window_s / 2, t[-1] - window_s))
    chosen = rows[(t >= start) & (t <= start + window_s)]
    return np.asarray(chosen, dtype=np.float64)


def trajectory(labels: Labels, estimates: Mapping[str, F64], path: Path) -> Path:
    """Each model's force against the sensor over a six-second window; returns ``path``."""
    import matplotlib.pyplot as plt

    window = trajectory_window(labels)
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    if window is not None:
        rows = window.astype(np.int64)
        t = labels.timestamp_s[rows] - labels.timestamp_s[rows][0]
        for a, name in enumerate(FORCE_LABELS):
            ax = axes[a]
            ax.plot(t, labels.force_n[rows, a], color="black", lw=2.0, label="sensor")
            for label, est in estimates.items():
                ax.plot(t, est[rows, a], lw=1.0, label=label)
            ax.set_ylabel(f"{name} (N)")
            ax.grid(alpha=0.3)
        axes[0].set_title(f"{labels.clip[rows[0]]}: estimates against the sensor")
        axes[0].legend(ncol=min(4, len(estimates) + 1), fontsize="small")
    axes[-1].set_xlabel("time (s)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
