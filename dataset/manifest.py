"""Building a split manifest (contract 3) from a folder of sessions and a preset or rules.

Rules, as a TOML or JSON file (the ``paper`` preset in ``schemas.split_rules`` has the same shape)::

    [[splits.train]]
    configurations = ["C", "L2", "R2"]   # or configuration = "C"; omitted: any configuration
    materials = ["M1"]                   # or material = "M1"; omitted: any material
    tools = ["T1"]                       # or tool = "T1"; omitted: any tool
    count = 4                            # clips for EACH listed configuration; omitted: all left

    [[splits.test_unseen]]
    clips = ["C_M2_T1_00"]               # or name clips outright

    [trims.test_seen]
    head_frames = 80
    tail_frames = 10

Clips are assigned split by split (train, val, test_seen, test_unseen), rule by rule; named
clips first. A clip taken by one rule is no longer eligible for any other, so no clip lands in
two splits. Among eligible clips (sorted by name) a rule takes the first ``count``, or, with a
seed, a seeded choice that depends only on the seed, the split, the rule and the configuration,
so editing one rule does not reshuffle the others.
"""

from __future__ import annotations

import json
import random
import tomllib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from dataset.errors import (
    DuplicateClipError,
    ManifestError,
    NotEnoughClipsError,
    OutsideRootError,
    RulesError,
)
from schemas.conditions import ClipName, Configuration
from schemas.files import sha256_file, write_bytes_atomic
from schemas.manifest import ManifestSource, Split, SplitManifest
from schemas.split_rules import SPLIT_PRESETS, SplitRules, split_preset
from sessions.reader import SessionReader


def load_rules(path: Path) -> SplitRules:
    """Read a rules file (``.toml``, or JSON otherwise); errors name the file and field."""
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise RulesError(f"{path}: cannot read rules: {exc.strerror or exc}") from exc
    try:
        if path.suffix.lower() == ".toml":
            data: Any = tomllib.loads(raw.decode("utf-8"))
        else:
            data = json.loads(raw)
    except (tomllib.TOMLDecodeError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise RulesError(f"{path}: not valid {path.suffix.lstrip('.') or 'JSON'}: {exc}") from exc
    return _validate_rules(data, str(path))


def preset_rules(name: str) -> SplitRules:
    """A copy of the rules of a named preset (``paper``, in ``schemas.split_rules``)."""
    if name not in SPLIT_PRESETS:
        known = ", ".join(sorted(SPLIT_PRESETS))
        raise RulesError(f"preset {name!r}: unknown (known: {known})")
    return split_preset(name)


def _validate_rules(data: Any, where: str) -> SplitRules:
    try:
        return SplitRules.model_validate(data)
    except ValidationError as exc:
        msgs = [
            f"{where}: {'.'.join(str(p) for p in e['loc']) or '(top level)'}: {e['msg']}"
            for e in exc.errors()
        ]
        raise RulesError("\n".join(msgs)) from exc


@dataclass(frozen=True)
class SessionEntry:
    """One session file found under the sessions root, with what the manifest records."""

    clip: ClipName
    path: Path
    relative_path: str
    sha256: str
    duration_s: float
    operator: str

    def source(self) -> ManifestSource:
        """The manifest's record of this session."""
        return ManifestSource(
            clip=self.clip,
            path=self.relative_path,
            sha256=self.sha256,
            duration_s=round(self.duration_s, 6),
            operator=self.operator,
        )


def scan_sessions(
    root: Path,
    *,
    strict: bool = False,
    progress: Callable[[Path, int, int], None] | None = None,
) -> list[SessionEntry]:
    """Every ``*.mcap`` under ``root`` (recursively), by clip name, from metadata only.

    Refuses a file that resolves outside ``root`` (a link pointing away) and two files of the
    same clip. Reader errors (foreign file, bad metadata) propagate, naming the file.
    ``progress(path, done, total)`` is called before each file.
    """
    if not root.is_dir():
        raise ManifestError(f"{root}: not a folder of sessions")
    root_abs = root.resolve()
    entries: dict[str, SessionEntry] = {}
    paths = sorted(p for p in root.rglob("*.mcap") if p.is_file())
    for done, path in enumerate(paths):
        if progress is not None:
            progress(path, done, len(paths))
        full = path.resolve()
        if not full.is_relative_to(root_abs):
            raise OutsideRootError(
                f"{path}: resolves to {full}, outside the sessions root {root_abs}"
            )
        relative = path.relative_to(root).as_posix()
        with SessionReader(path, strict=strict) as reader:
            clip = reader.info.clip
            duration_s = reader.duration_s
            operator = reader.info.operator
        if clip.name in entries:
            raise DuplicateClipError(
                f"clip {clip.name} is in two session files: {entries[clip.name].path} and {path}"
            )
        entries[clip.name] = SessionEntry(
            clip, path, relative, sha256_file(path), duration_s, operator
        )
    return [entries[name] for name in sorted(entries)]


def _rng_for(seed: int, split: Split, rule_index: int, group: str) -> random.Random:
    return random.Random(f"forcekit-manifest:{seed}:{split.value}:{rule_index}:{group}")


def assign_splits(
    entries: Sequence[SessionEntry], rules: SplitRules, *, seed: int | None = None
) -> dict[Split, list[SessionEntry]]:
    """Assign sessions to splits by ``rules`` (see the module docstring for the order).

    Raises ``NotEnoughClipsError`` listing every rule that finds too few clips, and
    ``DuplicateClipError`` for a clip named by two rules.
    """
    by_name = {e.clip.name: e for e in entries}
    taken: dict[str, Split] = {}
    chosen: dict[Split, list[SessionEntry]] = {s: [] for s in Split}
    shortfalls: list[str] = []
    # Named clips first, so pattern rules never take them.
    for split in Split:
        for k, rule in enumerate(rules.splits.get(split, []), start=1):
            for name in rule.clips or []:
                canonical = ClipName.parse(name).name
                if canonical in taken:
                    raise DuplicateClipError(
                        f"clip {canonical} is named in both {taken[canonical]} and {split} "
                        f"(rule {k} of {split})"
                    )
                if canonical not in by_name:
                    shortfalls.append(
                        f"{split} rule {k} ({rule.describe()}): no session has clip {canonical}"
                    )
                    continue
                taken[canonical] = split
                chosen[split].append(by_name[canonical])
    for split in Split:
        for k, rule in enumerate(rules.splits.get(split, []), start=1):
            if rule.clips is not None:
                continue
            groups: list[Configuration | None] = (
                list(rule.configurations) if rule.configurations else [None]
            )
            for group in groups:
                eligible = [
                    e
                    for e in entries
                    if e.clip.name not in taken
                    and rule.matches(e.clip)
                    and (group is None or e.clip.configuration == group)
                ]
                eligible.sort(key=lambda e: e.clip.name)
                need = len(eligible) if rule.count is None else rule.count
                if len(eligible) < need:
                    where = f" for configuration {group}" if group is not None else ""
                    shortfalls.append(
                        f"{split} rule {k} ({rule.describe()}){where}: needs {need} clips, "
                        f"found {len(eligible)} eligible"
                    )
                    continue
                if seed is None or need == len(eligible):
                    picked = eligible[:need]
                else:
                    picked = _rng_for(seed, split, k, str(group)).sample(eligible, need)
                for e in picked:
                    taken[e.clip.name] = split
                chosen[split].extend(picked)
    if shortfalls:
        raise NotEnoughClipsError("too few clips:\n  " + "\n  ".join(shortfalls))
    return {s: sorted(v, key=lambda e: e.clip.name) for s, v in chosen.items()}


@dataclass(frozen=True)
class BuiltManifest:
    """A manifest and the clips found under the root that no rule took."""

    manifest: SplitManifest
    unused_clips: list[str]


def build_manifest(
    sessions_root: Path,
    rules: SplitRules,
    *,
    preset: str | None = None,
    seed: int | None = None,
    strict: bool = False,
    progress: Callable[[Path, int, int], None] | None = None,
) -> BuiltManifest:
    """Scan ``sessions_root`` and assign its clips by ``rules``; the result is validated."""
    entries = scan_sessions(sessions_root, strict=strict, progress=progress)
    assigned = assign_splits(entries, rules, seed=seed)
    try:
        manifest = SplitManifest(
            sessions_root=str(sessions_root),
            preset=preset,
            seed=seed,
            splits={s: [e.source() for e in v] for s, v in assigned.items()},
            trims=dict(rules.trims),
        )
    except ValidationError as exc:  # e.g. a path the contract refuses
        raise ManifestError(f"{sessions_root}: the manifest would be invalid: {exc}") from exc
    used = {src.clip.name for _s, src in manifest.sources()}
    unused = sorted(e.clip.name for e in entries if e.clip.name not in used)
    return BuiltManifest(manifest, unused)


def manifest_json(manifest: SplitManifest) -> str:
    """The manifest as written: indented JSON, clips by name (``C_M1_T1_03``) for hand edits."""
    data = manifest.model_dump(mode="json")
    for sources in data["splits"].values():
        for source in sources:
            clip = source["clip"]
            if isinstance(clip, dict):
                source["clip"] = ClipName.model_validate(clip).name
    return json.dumps(data, indent=2) + "\n"


def write_manifest(manifest: SplitManifest, path: Path, *, overwrite: bool = False) -> Path:
    """Write ``manifest`` to ``path`` atomically (a temporary file, then a rename)."""
    if path.exists() and not overwrite:
        raise ManifestError(f"{path}: already exists (pass overwrite / --force to replace it)")
    write_bytes_atomic(path, manifest_json(manifest).encode("utf-8"), fsync=True)
    return path


def split_counts(manifest: SplitManifest) -> dict[Split, dict[str, int]]:
    """Per split: clips per scoring condition (and ``total``), for printing."""
    out: dict[Split, dict[str, int]] = {}
    for split in Split:
        sources = manifest.splits.get(split, [])
        counts: dict[str, int] = {}
        for src in sources:
            key = str(src.condition)
            counts[key] = counts.get(key, 0) + 1
        counts["total"] = len(sources)
        out[split] = counts
    return out
