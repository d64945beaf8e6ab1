"""The dataset card: ``README.md`` at a curated dataset's root, for Hugging Face ``datasets``
and for people.

Without a card, ``datasets.load_dataset(DIR)`` infers splits from folder names: it merges
``test_seen`` and ``test_unseen`` into one ``test`` split and renames ``val`` to
``validation``, so the seen/unseen split behind the study's Table I is lost silently. The card's
YAML front matter names each split's files (``configs:``) and the row features
(``dataset_info:``), so ``load_dataset(DIR)`` returns exactly our splits with images decoded.

Below it, a short summary generated from ``info.json`` and the manifest: clips per split and
condition, rows, frame rate, image size and crop, the curation method, the trims and the
manifest's preset. ``license:`` is left empty for the lab to fill in.

The card is a pure function of (``info``, manifest): no clock, no host name, so rerunning a
curation gives the same bytes. It is written under a temporary name and renamed.
"""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

from dataset.errors import DatasetError
from schemas.conditions import Condition
from schemas.dataset import ROW_COLUMNS, DatasetInfo
from schemas.files import write_bytes_atomic
from schemas.manifest import Split, SplitManifest

#: The card's file name (what ``datasets`` and the Hugging Face hub look for).
CARD_FILE = "README.md"
#: Glob of one split's shards, relative to the dataset root (contract 4's layout).
SPLIT_GLOB = "data/{split}/*.parquet"

_CONDITION_ORDER = {c.value: i for i, c in enumerate(Condition)}


class CardError(DatasetError):
    """The dataset card cannot be written."""


def _yaml_str(text: str) -> str:
    """A YAML scalar for ``text``: JSON strings are valid YAML and need no escaping rules."""
    return json.dumps(text, ensure_ascii=False)


def _feature_lines() -> list[str]:
    """``dataset_info.features`` in the ``datasets`` YAML layout, from contract 4's columns.

    Fixed-length arrays use ``sequence:`` with ``length:``, which datasets 2.x to 5.x read
    alike (the same choice as the shards' ``huggingface`` metadata)."""
    lines: list[str] = []
    for name, (kind, length) in ROW_COLUMNS.items():
        lines.append(f"  - name: {name}")
        if kind == "image":
            lines.append("    dtype: image")
        elif length is None:
            lines.append(f"    dtype: {kind}")
        else:
            lines.append(f"    sequence: {kind}")
            lines.append(f"    length: {length}")
    return lines


def card_splits(info: DatasetInfo) -> list[Split]:
    """The splits the card lists: those with at least one shard, in contract order (a split
    whose glob matches nothing would make ``load_dataset`` fail)."""
    return [s for s in Split if s in info.splits and info.shards_of(s)]


def _front_matter(info: DatasetInfo) -> list[str]:
    lines = [
        "---",
        "# Filled in by the lab that owns the recordings: an SPDX id (e.g. cc-by-4.0) or other.",
        "license:",
        "pretty_name: " + _yaml_str("forcekit force-estimation dataset"),
        "tags:",
        "  - robotics",
        "  - force-estimation",
        "  - surgical-robotics",
        "  - image",
        "configs:",
        "  - config_name: default",
        "    default: true",
        "    data_files:",
    ]
    for split in card_splits(info):
        lines.append(f"      - split: {split.value}")
        lines.append("        path: " + _yaml_str(SPLIT_GLOB.format(split=split.value)))
    lines += ["dataset_info:", "  features:"]
    lines += ["  " + line for line in _feature_lines()]
    lines.append("---")
    return lines


def _clip_table(info: DatasetInfo) -> list[str]:
    """Markdown table: clips per split (rows) × condition (columns), then rows per split."""
    counts: dict[Split, Counter[str]] = {s: Counter() for s in info.splits}
    for src in info.sources:
        counts.setdefault(src.split, Counter())[str(src.clip.condition)] += 1
    conditions = sorted(
        {c for cnt in counts.values() for c in cnt}, key=lambda c: _CONDITION_ORDER.get(c, 99)
    )
    head = ["split", *conditions, "clips", "rows"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for split in Split:
        if split not in info.splits:
            continue
        cnt = counts.get(split, Counter())
        cells = [str(cnt[c]) if cnt[c] else "-" for c in conditions]
        summary = info.splits[split]
        lines.append(
            f"| {split.value} | "
            + " | ".join([*cells, str(len(summary.clips)), str(summary.rows)])
            + " |"
        )
    return lines


def _curation_lines(info: DatasetInfo, manifest: SplitManifest | None) -> list[str]:
    p = info.parameters
    if info.image_size is not None:
        size = f"{info.image_size[0]}×{info.image_size[1]} px"
    else:
        size = "mixed sizes (see info.json)"
    if p.no_crop:
        crop = "whole frames (no crop)"
    elif p.crop is not None:
        crop = f"cropped to x={p.crop.x}, y={p.crop.y}, {p.crop.width}×{p.crop.height} px"
    else:
        crop = "cropped to each session's tissue box (per clip in info.json `sources`)"
    method = (
        "latest sample of each stream at each frame (`hold`, as the study extracted)"
        if p.method == "hold"
        else "low-passed and interpolated at each frame's time (`interp`)"
    )
    lines = [
        f"- Frame rate: {info.fps:g} Hz, one row per camera frame.",
        f"- Images: PNG, {size}, {crop}.",
        f"- Resampling: {method}.",
    ]
    trims = [
        f"{s.value} drops the first {h} and last {t} frames of each clip"
        for s, (h, t) in sorted(info.trims.items(), key=lambda kv: list(Split).index(kv[0]))
        if h or t
    ]
    lines.append("- Trims: " + ("; ".join(trims) + "." if trims else "none."))
    if manifest is not None:
        rule = f"preset `{manifest.preset}`" if manifest.preset else "a hand-written manifest"
        if manifest.seed is not None:
            rule += f", seed {manifest.seed}"
        lines.append(f"- Split rules: {rule} (`manifest.json` lists every source and its sha256).")
    lines.append(
        "- Statistics in `info.json` (`stats`: count, mean, std, min, max per feature) are "
        "computed on `train` only."
    )
    if info.software_version:
        lines.append(f"- Curated by forcekit {info.software_version}.")
    return lines


def render_dataset_card(info: DatasetInfo, manifest: SplitManifest | None = None) -> str:
    """The card's text for a dataset described by ``info`` (and the manifest it was built
    from, for its rules). Deterministic: same arguments, same text."""
    n_clips = len(info.sources)
    n_rows = sum(s.rows for s in info.splits.values())
    lines = _front_matter(info)
    lines += [
        "",
        "# Force-estimation dataset",
        "",
        f"{n_clips} clips, {n_rows} frames of a surgical-robot rig: a camera image of the "
        "tissue, the robot's 54-feature state and the force sensor's force (N, sensor frame) "
        "per frame, curated by forcekit from its session recordings. Splits keep the study's "
        "seen and unseen conditions apart: `test_seen` holds configurations seen in training, "
        "`test_unseen` unseen configurations, the unseen material (M2) and the unseen tool (T2).",
        "",
        "## Clips per split and condition",
        "",
        *_clip_table(info),
        "",
        "## Curation",
        "",
        *_curation_lines(info, manifest),
        "",
        "## Loading",
        "",
        "```python",
        "import datasets",
        'ds = datasets.load_dataset("path/to/this/folder")   # '
        + ", ".join(s.value for s in card_splits(info)),
        "```",
        "",
        "Columns: `clip`, `condition`, `configuration`, `material`, `tool`, `frame_index`, "
        "`timestamp` (s from the clip's start), `image` (PNG), `state` (54 float32, order in "
        "`info.json` `state_features`), `force` and `torque` (3 float32 each, sensor frame), "
        "`jacobian` (36 float32, 6×6 row-major body Jacobian), `flags` (quality bits).",
        "",
    ]
    return "\n".join(lines)


def write_dataset_card(
    root: Path, info: DatasetInfo, manifest: SplitManifest | None = None
) -> Path:
    """Write ``root/README.md`` atomically (temporary name, then rename); returns its path."""
    path = Path(root) / CARD_FILE
    try:
        write_bytes_atomic(path, render_dataset_card(info, manifest).encode("utf-8"))
    except OSError as exc:
        raise CardError(f"{path}: cannot write the dataset card: {exc.strerror or exc}") from exc
    return path
