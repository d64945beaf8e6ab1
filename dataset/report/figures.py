"""The reports' plots, each a function of plain arrays returning PNG bytes (matplotlib, Agg)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from dataset.report.html import figure_png, image_png
from schemas.session import CropBox

F64 = npt.NDArray[np.float64]
U8 = npt.NDArray[np.uint8]

AXES = ("fx", "fy", "fz")
_AXIS_COLOURS = ("tab:blue", "tab:orange", "tab:green")


def _plt() -> Any:
    """pyplot on the Agg backend (no display; imported late, it is slow to import)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def force_histograms(by_split: dict[str, F64]) -> bytes:
    """One panel per force axis, one step histogram per split (density), N."""
    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(12, 2.8), constrained_layout=True)
    for k, ax in enumerate(axes):
        values = [f[:, k] for f in by_split.values() if len(f)]
        if not values:
            continue
        lo, hi = float(min(v.min() for v in values)), float(max(v.max() for v in values))
        bins = np.linspace(lo, hi if hi > lo else lo + 1.0, 41)
        for name, f in by_split.items():
            if len(f):
                ax.hist(f[:, k], bins=bins, density=True, histtype="step", lw=1.2, label=name)
        ax.set(title=f"{AXES[k]} (sensor frame)", xlabel="N", ylabel="density")
    axes[0].legend(fontsize=7)
    return figure_png(fig)


@dataclass(frozen=True)
class ClipTrace:
    """One clip's rows for a small multiple: times s, force (n, 3) N, a state channel."""

    clip: str
    split: str
    t_s: F64
    force_n: F64
    state: F64
    state_label: str
    flagged: npt.NDArray[np.bool_]
    trimmed_s: tuple[tuple[float, float], ...]
    """Time spans dropped by the split's trim (shaded)."""


def clip_traces(traces: Sequence[ClipTrace], columns: int = 6) -> bytes:
    """Small multiples: per clip the three force axes, a state channel on a second axis (grey),
    trimmed spans shaded and flagged rows marked in red along the bottom."""
    plt = _plt()
    n = max(1, len(traces))
    cols = min(columns, n)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(
        rows, cols, figsize=(2.5 * cols, 1.9 * rows), squeeze=False, constrained_layout=True
    )
    for ax in axes.flat[len(traces) :]:
        ax.axis("off")
    for ax, tr in zip(axes.flat, traces, strict=False):
        for a, b in tr.trimmed_s:
            ax.axvspan(a, b, color="#f5c48a", alpha=0.6, lw=0)
        for k in range(3):
            ax.plot(tr.t_s, tr.force_n[:, k], lw=0.6, color=_AXIS_COLOURS[k])
        if tr.flagged.any():
            lo = ax.get_ylim()[0]
            ax.plot(tr.t_s[tr.flagged], np.full(int(tr.flagged.sum()), lo), "|", color="red", ms=4)
        twin = ax.twinx()
        twin.plot(tr.t_s, tr.state, lw=0.6, color="0.55", ls="--")
        twin.tick_params(labelsize=5, colors="0.45")
        ax.tick_params(labelsize=5)
        ax.set_title(f"{tr.clip} · {tr.split}", fontsize=6.5)
    if traces:
        fig.suptitle(
            f"force fx fy fz (N, blue orange green), {traces[0].state_label} (grey, dashed), "
            "trims shaded, flagged rows red",
            fontsize=8,
        )
    return figure_png(fig, dpi=80)


def frame_with_box(rgb: U8, box: CropBox | None, width_px: int = 260) -> bytes:
    """A frame scaled to ``width_px`` wide with ``box`` (source pixels) drawn in green."""
    img = rgb.copy()
    if box is not None:
        thick = max(1, img.shape[1] // 200)
        cv2.rectangle(
            img, (box.x, box.y), (box.x + box.width - 1, box.y + box.height - 1), (0, 220, 0), thick
        )
    scale = width_px / img.shape[1]
    if scale != 1.0:
        interp = cv2.INTER_AREA if scale < 1.0 else cv2.INTER_NEAREST
        size = (width_px, max(1, round(img.shape[0] * scale)))
        img = np.asarray(cv2.resize(img, size, interpolation=interp), dtype=np.uint8)
    return image_png(np.ascontiguousarray(img))


def clock_residuals(devices: dict[str, tuple[list[str], F64, F64]]) -> bytes:
    """Per device (panel): each clip's median and largest delay above the fitted clock, ms."""
    plt = _plt()
    n = max(1, len(devices))
    fig, axes = plt.subplots(1, n, figsize=(4.0 * n, 2.8), squeeze=False, constrained_layout=True)
    for ax, (device, (clips, median_s, max_s)) in zip(axes.flat, devices.items(), strict=False):
        x = np.arange(len(clips))
        ax.plot(x, 1e3 * median_s, "o", ms=3, label="median")
        ax.plot(x, 1e3 * max_s, "v", ms=3, label="largest")
        ax.set(title=device, xlabel="clip (manifest order)", ylabel="delay above fit, ms")
        ax.set_yscale("symlog", linthresh=0.1)
        ax.legend(fontsize=7)
    return figure_png(fig)


def stream_rates(series: dict[str, tuple[F64, F64, float | None]]) -> bytes:
    """Per topic (small multiple): messages per second over time, with the nominal rate."""
    plt = _plt()
    n = max(1, len(series))
    cols = min(3, n)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(
        rows, cols, figsize=(4.0 * cols, 1.7 * rows), squeeze=False, constrained_layout=True
    )
    for ax in axes.flat[len(series) :]:
        ax.axis("off")
    for ax, (topic, (t_s, rate_hz, nominal)) in zip(axes.flat, series.items(), strict=False):
        ax.step(t_s, rate_hz, where="post", lw=0.8)
        if nominal:
            ax.axhline(nominal, color="0.6", ls=":", lw=0.8)
            ax.set_ylim(0, 1.3 * max(nominal, float(rate_hz.max()) if len(rate_hz) else 0.0))
        ax.set_title(topic, fontsize=8)
        ax.tick_params(labelsize=6)
        ax.set_ylabel("Hz", fontsize=7)
    return figure_png(fig, dpi=80)


def force_trace(t_s: F64, force_n: F64, psm_t_s: F64, psm_force_n: F64) -> bytes:
    """The force sensor's force over time and, below, the dVRK's own estimate, N."""
    plt = _plt()
    fig, (a, b) = plt.subplots(2, 1, figsize=(12, 4.2), sharex=True, constrained_layout=True)
    for k in range(3):
        if len(t_s):
            a.plot(t_s, force_n[:, k], lw=0.5, color=_AXIS_COLOURS[k], label=AXES[k])
        if len(psm_t_s):
            b.plot(psm_t_s, psm_force_n[:, k], lw=0.5, color=_AXIS_COLOURS[k], label=AXES[k])
    a.set(title="force sensor (sensor frame)", ylabel="N")
    b.set(title="dVRK wrench estimate (body frame)", ylabel="N", xlabel="s from session start")
    a.legend(fontsize=7, loc="upper right")
    return figure_png(fig)
