"""``acq report DATASET``: one page a curator reads to judge a curated dataset before training.

From ``info.json``, the manifest beside it and the shards' small columns: clips per split ×
condition (coloured by count), each split's force distribution, a force-and-state trace per
clip (small multiples, trims shaded, flagged rows marked), a few frames per condition with the
crop box, coverage and gap flags per clip, the clock fit per device, and the train-only
statistics. Frames with their crop box come from the source sessions when they can be found
(``sessions_root``, else the manifest's root); otherwise the curated crops are shown and the
page says so.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from dataset.errors import DatasetError
from dataset.report import figures
from dataset.report.html import Page, ReportError, count_colour
from dataset.report.sessions import session_frames
from dataset.shards import read_split
from schemas.conditions import Condition
from schemas.dataset import (
    INFO_FILE,
    MANIFEST_FILE,
    DatasetInfo,
    QualityFlag,
    SourceInfo,
    load_dataset_info,
)
from schemas.errors import SchemaError
from schemas.features import STATE_FEATURES
from schemas.manifest import Split, SplitManifest, load_manifest
from schemas.session import CropBox

F64 = npt.NDArray[np.float64]

#: Where each clip's frames are taken (fractions of its length).
FRAME_FRACTIONS = (0.2, 0.5, 0.8)
#: Width of each frame on the page, px (three per condition, two conditions to a row).
FRAME_WIDTH_PX = 184
#: The state channel drawn beside the force: the insertion joint (m, shown in mm).
TRACE_STATE = "q3"
_FLAG_NAMES: tuple[tuple[str, int], ...] = (
    ("force gap", QualityFlag.FORCE_GAP),
    ("PSM gap", QualityFlag.PSM_GAP),
    ("force uncovered", QualityFlag.FORCE_UNCOVERED),
    ("PSM uncovered", QualityFlag.PSM_UNCOVERED),
    ("camera drop", QualityFlag.CAMERA_DROP),
)
_CONDITION_ORDER = {c.value: i for i, c in enumerate(Condition)}
_COLUMNS = ["clip", "condition", "frame_index", "timestamp", "force", "state", "flags"]


@dataclass(frozen=True)
class _SplitRows:
    clip: npt.NDArray[np.str_]
    frame_index: npt.NDArray[np.int64]
    t_s: F64
    force_n: F64
    state: F64
    flags: npt.NDArray[np.int64]


def _fixed(col: pa.ChunkedArray, width: int) -> F64:
    flat = pc.list_flatten(col).to_numpy(zero_copy_only=False)
    return np.asarray(flat, np.float64).reshape(-1, width)


def _read_rows(root: Path, split: Split) -> _SplitRows:
    try:
        t = read_split(root, split, columns=_COLUMNS)
    except DatasetError as exc:
        raise ReportError(str(exc)) from exc
    return _SplitRows(
        clip=np.asarray(t.column("clip").to_pylist(), dtype=np.str_),
        frame_index=np.asarray(t.column("frame_index").to_numpy(), np.int64),
        t_s=np.asarray(t.column("timestamp").to_numpy(), np.float64),
        force_n=_fixed(t.column("force"), 3),
        state=_fixed(t.column("state"), len(STATE_FEATURES)),
        flags=np.asarray(t.column("flags").to_numpy(), np.int64),
    )


def _conditions(info: DatasetInfo) -> list[str]:
    found = {str(s.clip.condition) for s in info.sources}
    return sorted(found, key=lambda c: _CONDITION_ORDER.get(c, 99))


def _splits(info: DatasetInfo) -> list[Split]:
    return [s for s in Split if s in info.splits]


def _clips_section(page: Page, info: DatasetInfo) -> None:
    sec = page.section("clips", "Clips per split and condition")
    conditions = _conditions(info)
    counts: dict[Split, Counter[str]] = {s: Counter() for s in _splits(info)}
    for src in info.sources:
        counts.setdefault(src.split, Counter())[str(src.clip.condition)] += 1
    top = max((c for cnt in counts.values() for c in cnt.values()), default=0)
    rows, styles = [], []
    for split in _splits(info):
        cnt = counts[split]
        cells = [str(cnt[c]) if cnt[c] else "" for c in conditions]
        rows.append([split.value, *cells, sum(cnt.values()), info.splits[split].rows])
        styles.append(["", *(count_colour(cnt[c], top) for c in conditions), "", ""])
    sec.table(["split", *conditions, "clips", "rows"], rows, styles=styles)
    sec.text("Cells are coloured by clip count (darker: more clips); an empty cell: none.")


def _force_section(page: Page, data: dict[Split, _SplitRows]) -> None:
    sec = page.section("force", "Force distribution per split")
    sec.image(
        figures.force_histograms({s.value: r.force_n for s, r in data.items()}),
        "Sensor force per axis, one histogram per split (density).",
    )
    rows = []
    for split, r in data.items():
        if len(r.force_n):
            mag = np.linalg.norm(r.force_n, axis=1)
            rows.append(
                [split.value, len(mag), f"{mag.mean():.3f}", f"{np.percentile(mag, 99):.3f}"]
            )
    sec.table(["split", "rows", "mean |f| (N)", "99th pct |f| (N)"], rows)


def _trimmed_spans(t_s: F64, trim: tuple[int, int], fps: float) -> tuple[tuple[float, float], ...]:
    """The time spans a split's trim dropped before and after a clip's kept rows."""
    head, tail = trim
    spans: list[tuple[float, float]] = []
    if head and len(t_s):
        spans.append((float(t_s[0]) - head / fps, float(t_s[0])))
    if tail and len(t_s):
        spans.append((float(t_s[-1]), float(t_s[-1]) + tail / fps))
    return tuple(spans)


def _traces_section(page: Page, info: DatasetInfo, data: dict[Split, _SplitRows]) -> None:
    sec = page.section("traces", "Force and state per clip")
    k = STATE_FEATURES.index(TRACE_STATE)
    traces: list[figures.ClipTrace] = []
    for src in info.sources:
        r = data.get(src.split)
        if r is None:
            continue
        sel = r.clip == src.clip.name
        order = np.argsort(r.frame_index[sel], kind="stable")
        t = r.t_s[sel][order]
        traces.append(
            figures.ClipTrace(
                clip=src.clip.name,
                split=src.split.value,
                t_s=t,
                force_n=r.force_n[sel][order],
                state=1e3 * r.state[sel][order][:, k],
                state_label="insertion q3 (mm)",
                flagged=r.flags[sel][order] != 0,
                trimmed_s=_trimmed_spans(t, info.trims.get(src.split, (0, 0)), info.fps),
            )
        )
    sec.image(
        figures.clip_traces(traces),
        f"{len(traces)} clips in manifest order: force (N, sensor frame) and the insertion "
        "joint; the trimmed head and tail of each clip are shaded.",
    )


def _sessions_root(root: Path, manifest: SplitManifest | None, given: Path | None) -> Path | None:
    if given is not None:
        return Path(given)
    if manifest is None:
        return None
    as_given = Path(manifest.sessions_root)
    for candidate in (as_given, root.parent / as_given, root / as_given):
        if candidate.is_dir():
            return candidate
    return None


def _curated_frames(root: Path, info: DatasetInfo, src: SourceInfo) -> list[tuple[bytes, str]]:
    """The clip's curated images at ``FRAME_FRACTIONS`` (when its session is not at hand)."""
    out: list[tuple[bytes, str]] = []
    for shard in info.shards_of(src.split):
        if src.clip.name not in shard.clips:
            continue
        t = pq.read_table(
            root / shard.path,
            columns=["frame_index", "image"],
            filters=[("clip", "=", src.clip.name)],
        )
        frames = t.column("frame_index").to_pylist()
        images = t.column("image").to_pylist()
        for f in FRAME_FRACTIONS:
            i = min(len(frames) - 1, round(f * (len(frames) - 1)))
            if i >= 0:
                bgr = cv2.imdecode(np.frombuffer(images[i]["bytes"], np.uint8), cv2.IMREAD_COLOR)
                if bgr is None:
                    continue
                rgb = np.asarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), dtype=np.uint8)
                out.append(
                    (
                        figures.frame_with_box(rgb, None, width_px=FRAME_WIDTH_PX),
                        f"frame {frames[i]} (curated)",
                    )
                )
        break
    return out


def _frames_section(
    page: Page, root: Path, info: DatasetInfo, sessions: Path | None, manifest: SplitManifest | None
) -> None:
    sec = page.section("frames", "Frames per condition with the crop box")
    paths = {}
    if manifest is not None:
        paths = {s.clip.name: s.path for _split, s in manifest.sources()}
    first: dict[str, SourceInfo] = {}
    for src in info.sources:
        first.setdefault(str(src.clip.condition), src)
    missing: list[str] = []
    groups: list[tuple[str, list[tuple[bytes, str]]]] = []
    for condition in _conditions(info):
        src = first[condition]
        rel = paths.get(src.clip.name, src.path)
        path = sessions / rel if sessions is not None else None
        items: list[tuple[bytes, str]] = []
        if path is not None and path.is_file():
            try:
                session, frames = session_frames(path, FRAME_FRACTIONS)
            except DatasetError as exc:
                missing.append(f"{src.clip.name}: {exc}")
            else:
                box: CropBox | None = None
                if not info.parameters.no_crop:
                    box = info.parameters.crop or src.crop_box or session.rig.tissue_crop_box
                items = [
                    (
                        figures.frame_with_box(fr.rgb, box, width_px=FRAME_WIDTH_PX),
                        f"at {fr.time_s:.1f} s",
                    )
                    for fr in frames
                ]
        else:
            missing.append(src.clip.name)
        if not items:
            items = _curated_frames(root, info, src)
        groups.append((f"{condition}: {src.clip.name}", items))
    sec.image_groups(groups)
    if missing:
        sec.text(
            "Sessions not found for "
            + ", ".join(missing)
            + ": their curated crops are shown instead (pass the sessions folder to see the "
            "whole frames with the crop box).",
            cls="note",
        )
    else:
        sec.text("Whole source frames; the green box is the crop the dataset's images come from.")


def _coverage_section(page: Page, info: DatasetInfo, data: dict[Split, _SplitRows]) -> None:
    sec = page.section("coverage", "Coverage and gap flags per clip")
    head = ["clip", "split", "rows", "span (s)", *(n for n, _ in _FLAG_NAMES), "clean"]
    rows, styles = [], []
    for src in info.sources:
        r = data.get(src.split)
        if r is None:
            continue
        sel = r.clip == src.clip.name
        flags, t = r.flags[sel], r.t_s[sel]
        counts = [int(np.count_nonzero(flags & bit)) for _n, bit in _FLAG_NAMES]
        clean = int(np.count_nonzero(flags == 0))
        span = float(t.max() - t.min()) if len(t) else 0.0
        rows.append([src.clip.name, src.split.value, len(flags), f"{span:.2f}", *counts, clean])
        styles.append(
            [
                "",
                "",
                "",
                "",
                *("bad" if c else "ok" for c in counts),
                "" if clean == len(flags) else "bad",
            ]
        )
    sec.table(head, rows, styles=styles, left=2)
    sec.text(
        "Rows per quality flag: a gap in a source stream around the frame, a frame outside a "
        "stream's time span (its value is held, not interpolated), or dropped camera frames."
    )


def _alignment_section(page: Page, info: DatasetInfo) -> None:
    sec = page.section("alignment", "Clock fit per device")
    devices: dict[str, tuple[list[str], list[float], list[float]]] = {}
    for src in info.sources:
        for device, fit in src.clock_fit.items():
            clips, med, top = devices.setdefault(device, ([], [], []))
            clips.append(src.clip.name)
            med.append(float(fit.get("residual_s", np.nan)))
            top.append(float(fit.get("max_residual_s", np.nan)))
    if not devices:
        sec.text("info.json records no clock fits.", cls="note")
        return
    sec.image(
        figures.clock_residuals(
            {d: (c, np.asarray(m), np.asarray(t)) for d, (c, m, t) in sorted(devices.items())}
        ),
        "Per device and clip: the median and the largest receive delay above the fitted lower "
        "envelope (ms, log scale above 0.1 ms).",
    )
    rows = []
    for device in sorted(devices):
        fits = [s.clock_fit[device] for s in info.sources if device in s.clock_fit]
        drift = [f.get("drift_ppm", np.nan) for f in fits]
        clips, med, top = devices[device]
        worst = int(np.nanargmax(top)) if np.isfinite(top).any() else 0
        rows.append(
            [
                device,
                len(fits),
                f"{min(drift):.2f} … {max(drift):.2f}",
                f"{1e3 * float(np.nanmedian(med)):.3f}",
                f"{1e3 * top[worst]:.3f} ({clips[worst]})",
            ]
        )
    sec.table(["device", "clips", "drift (ppm)", "median delay (ms)", "largest delay (ms)"], rows)


def _stats_section(page: Page, info: DatasetInfo) -> None:
    sec = page.section("stats", "Training statistics (train split only)")
    names = {
        "state": list(info.state_features),
        "force": list(info.force_labels),
        "torque": list(info.torque_names),
    }
    rows, styles = [], []
    for key in ("force", "torque", "state"):
        stats = info.stats.get(key)
        if stats is None:
            continue
        for i, name in enumerate(names[key]):
            rows.append(
                [
                    f"{key}.{name}",
                    stats.count,
                    f"{stats.mean[i]:.5g}",
                    f"{stats.std[i]:.5g}",
                    f"{stats.min[i]:.5g}",
                    f"{stats.max[i]:.5g}",
                ]
            )
            styles.append(["", "", "", "bad" if stats.std[i] == 0 else "", "", ""])
    sec.table(["feature", "count", "mean", "std", "min", "max"], rows, styles=styles)
    sec.text(
        "The z-score statistics the estimators use; a zero standard deviation (red) is a "
        "feature that is constant in train and carries no information."
    )


def build_dataset_page(root: Path, *, sessions_root: Path | None = None) -> Page:
    """The report of the dataset at ``root`` (see the module docstring)."""
    root = Path(root)
    try:
        info = load_dataset_info(root / INFO_FILE)
    except SchemaError as exc:
        raise ReportError(str(exc)) from exc
    try:
        manifest: SplitManifest | None = load_manifest(root / MANIFEST_FILE)
    except SchemaError:
        manifest = None
    data = {s: _read_rows(root, s) for s in _splits(info)}
    rows = sum(s.rows for s in info.splits.values())
    size = f"{info.image_size[0]}×{info.image_size[1]} px" if info.image_size else "mixed sizes"
    page = Page(
        title=f"Dataset report: {root.name}",
        lead=(
            f"{root} · {len(info.sources)} clips, {rows} rows at {info.fps:g} Hz, images {size}, "
            f"method {info.parameters.method} · forcekit {info.software_version or '?'}"
        ),
    )
    _clips_section(page, info)
    _force_section(page, data)
    _traces_section(page, info, data)
    _frames_section(page, root, info, _sessions_root(root, manifest, sessions_root), manifest)
    _coverage_section(page, info, data)
    _alignment_section(page, info)
    _stats_section(page, info)
    return page


def write_dataset_report(root: Path, out: Path, *, sessions_root: Path | None = None) -> Path:
    """Build the dataset report and write it to ``out`` (atomically); returns ``out``."""
    return build_dataset_page(root, sessions_root=sessions_root).write(out)
