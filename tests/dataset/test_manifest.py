from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path

import pytest

from dataset.errors import (
    DatasetError,
    DuplicateClipError,
    ManifestError,
    NotEnoughClipsError,
    OutsideRootError,
    RulesError,
)
from dataset.manifest import (
    build_manifest,
    load_rules,
    manifest_json,
    preset_rules,
    split_counts,
    write_manifest,
)
from schemas.conditions import Condition
from schemas.manifest import Split, Trim, load_manifest
from tests.dataset import fixtures_sessions as fx


@pytest.fixture(scope="module")
def paper_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The paper preset's 42 clips plus one spare of each group (54 stub sessions)."""
    root = tmp_path_factory.mktemp("sessions")
    for name in fx.paper_clip_names(extra_per_group=1):
        fx.write_stub(root, name)
    return root


def _copy(src: Path, dst: Path, names: list[str]) -> Path:
    dst.mkdir(parents=True, exist_ok=True)
    for name in names:
        shutil.copy(src / f"{name}.mcap", dst / f"{name}.mcap")
    return dst


def test_paper_preset_counts_trims_and_sources(paper_root: Path) -> None:
    built = build_manifest(paper_root, preset_rules("paper"), preset="paper")
    m = built.manifest
    counts = split_counts(m)
    assert {s: c["total"] for s, c in counts.items()} == {
        Split.TRAIN: 14,
        Split.VAL: 7,
        Split.TEST_SEEN: 7,
        Split.TEST_UNSEEN: 14,
    }
    assert counts[Split.TRAIN] == {"C": 4, "L2": 4, "R2": 4, "Z2": 2, "total": 14}
    assert counts[Split.VAL] == {"C": 2, "L2": 2, "R2": 2, "Z2": 1, "total": 7}
    assert counts[Split.TEST_SEEN] == {"C": 2, "L2": 2, "R2": 2, "Z2": 1, "total": 7}
    unseen = counts[Split.TEST_UNSEEN]
    assert unseen == {
        "L1": 2, "L3": 2, "R1": 2, "R3": 2, "Z1": 1, "Z3": 1,
        str(Condition.UNSEEN_MATERIAL): 2, str(Condition.UNSEEN_TOOL): 2, "total": 14,
    }  # fmt: skip
    for split in (Split.TRAIN, Split.VAL, Split.TEST_SEEN):
        assert all((s.clip.material, s.clip.tool) == ("M1", "T1") for s in m.splits[split])
    names = [src.clip.name for _s, src in m.sources()]
    assert len(names) == len(set(names)) == 42
    assert len(built.unused_clips) == 12  # one spare per group
    assert m.trim(Split.TEST_SEEN) == Trim(head_frames=80, tail_frames=10)
    assert m.trim(Split.TEST_UNSEEN) == Trim(head_frames=80, tail_frames=10)
    assert m.trim(Split.TRAIN) == Trim()
    # Without a seed, the first clips by name: C_M1_T1_00..03 train, 04-05 val, 06-07 test.
    assert [s.clip.name for s in m.splits[Split.TRAIN]][:4] == [
        f"C_M1_T1_{i:02d}" for i in range(4)
    ]
    src = m.splits[Split.VAL][0]
    assert src.clip.name == "C_M1_T1_04"
    assert src.path == "C_M1_T1_04.mcap"
    assert src.sha256 == hashlib.sha256((paper_root / src.path).read_bytes()).hexdigest()
    assert src.duration_s == pytest.approx(2.5)
    assert src.operator == "tester"


def test_manifest_file_round_trips_and_names_clips(tmp_path: Path, paper_root: Path) -> None:
    m = build_manifest(paper_root, preset_rules("paper"), preset="paper", seed=5).manifest
    out = write_manifest(m, tmp_path / "sub" / "manifest.json")
    raw = json.loads(out.read_text())
    assert raw["splits"]["train"][0]["clip"] == m.splits[Split.TRAIN][0].clip.name
    assert load_manifest(out) == m
    assert [p.name for p in out.parent.iterdir()] == ["manifest.json"]  # no temporaries left
    with pytest.raises(ManifestError, match="already exists"):
        write_manifest(m, out)
    write_manifest(m, out, overwrite=True)


def test_seeded_choice_is_reproducible_and_seed_dependent(paper_root: Path) -> None:
    rules = preset_rules("paper")
    a = manifest_json(build_manifest(paper_root, rules, seed=1).manifest)
    b = manifest_json(build_manifest(paper_root, rules, seed=1).manifest)
    c = manifest_json(build_manifest(paper_root, rules, seed=2).manifest)
    plain = manifest_json(build_manifest(paper_root, rules).manifest)
    assert a == b
    assert a not in (c, plain)


def test_too_few_clips_names_the_rule(tmp_path: Path, paper_root: Path) -> None:
    names = [n for n in fx.paper_clip_names() if not n.startswith(("Z3", "L3_M1_T1_01"))]
    root = _copy(paper_root, tmp_path / "s", names)
    with pytest.raises(NotEnoughClipsError) as exc:
        build_manifest(root, preset_rules("paper"))
    text = str(exc.value)
    assert "test_unseen rule 4" in text and "configuration Z3: needs 1 clips, found 0" in text
    assert "test_unseen rule 1" in text and "configuration L3: needs 2 clips, found 1" in text
    assert isinstance(exc.value, DatasetError)


def test_link_outside_the_root_is_refused(tmp_path: Path, paper_root: Path) -> None:
    root = _copy(paper_root, tmp_path / "s", ["C_M1_T1_00"])
    elsewhere = fx.write_stub(tmp_path, "C_M1_T1_01")
    os.symlink(elsewhere, root / "C_M1_T1_01.mcap")
    with pytest.raises(OutsideRootError, match=r"C_M1_T1_01\.mcap: resolves to .* outside"):
        build_manifest(root, preset_rules("paper"))


def test_the_same_clip_in_two_files_is_refused(tmp_path: Path, paper_root: Path) -> None:
    root = _copy(paper_root, tmp_path / "s", ["C_M1_T1_00"])
    (root / "copy").mkdir()
    shutil.copy(root / "C_M1_T1_00.mcap", root / "copy" / "renamed.mcap")
    with pytest.raises(DuplicateClipError, match="C_M1_T1_00 is in two session files"):
        build_manifest(root, preset_rules("paper"))


def test_rules_toml_singular_keys_named_clips_and_subfolders(tmp_path: Path) -> None:
    root = tmp_path / "sessions"
    (root / "day1").mkdir(parents=True)
    for name in ("C_M1_T1_00", "C_M1_T1_01", "C_M1_T1_02", "L1_M1_T1_00"):
        fx.write_stub(root / "day1", name)
    fx.write_stub(root, "C_M2_T1_00")
    rules = tmp_path / "rules.toml"
    rules.write_text(
        """
[[splits.train]]
configuration = "C"
material = "M1"
count = 2

[[splits.val]]
configurations = ["C", "L1"]
tool = "T1"

[[splits.test_unseen]]
clips = ["C_M2_T1_00"]

[trims.val]
head_frames = 3
"""
    )
    m = build_manifest(root, load_rules(rules), preset="rules:rules.toml").manifest
    assert [s.clip.name for s in m.splits[Split.TRAIN]] == ["C_M1_T1_00", "C_M1_T1_01"]
    # count omitted: every eligible clip left (named clips are never taken by patterns)
    assert [s.clip.name for s in m.splits[Split.VAL]] == ["C_M1_T1_02", "L1_M1_T1_00"]
    assert [s.clip.name for s in m.splits[Split.TEST_UNSEEN]] == ["C_M2_T1_00"]
    assert m.splits[Split.TEST_SEEN] == []
    assert m.splits[Split.VAL][0].path == "day1/C_M1_T1_02.mcap"
    assert m.trim(Split.VAL) == Trim(head_frames=3)


def test_rules_json(tmp_path: Path, paper_root: Path) -> None:
    rules = tmp_path / "rules.json"
    rules.write_text(json.dumps({"splits": {"train": [{"configurations": ["Z1"], "count": 2}]}}))
    m = build_manifest(paper_root, load_rules(rules)).manifest
    assert [s.clip.name for s in m.splits[Split.TRAIN]] == ["Z1_M1_T1_00", "Z1_M1_T1_01"]


def test_a_clip_named_in_two_splits_is_refused(tmp_path: Path, paper_root: Path) -> None:
    rules = tmp_path / "rules.json"
    rules.write_text(
        json.dumps(
            {
                "splits": {
                    "train": [{"clips": ["C_M1_T1_00"]}],
                    "val": [{"clips": "C_M1_T1_00"}],
                }
            }
        )
    )
    with pytest.raises(DuplicateClipError, match="C_M1_T1_00 is named in both train and val"):
        build_manifest(paper_root, load_rules(rules))


def test_a_named_clip_without_a_session(tmp_path: Path, paper_root: Path) -> None:
    rules = tmp_path / "rules.json"
    rules.write_text(json.dumps({"splits": {"train": [{"clips": ["R3_M2_T2_09"]}]}}))
    with pytest.raises(NotEnoughClipsError, match=r"train rule 1.*no session has clip R3_M2_T2_09"):
        build_manifest(paper_root, load_rules(rules))


@pytest.mark.parametrize(
    ("text", "suffix", "match"),
    [
        (
            "[[splits.train]]\nconfiguration = 'Q7'\n",
            ".toml",
            r"splits\.train\.0\.configuration\.0: Input should be 'L3'",
        ),
        ("[[splits.train]]\ncolour = 'red'\n", ".toml", "colour"),
        ("[[splits.holdout]]\ncount = 1\n", ".toml", "holdout"),
        ("[[splits.train]]\ncount = 0\n", ".toml", "count"),
        ("[[splits.train]]\nclips = ['C_M1_T1_00']\ncount = 2\n", ".toml", "no count"),
        ("not toml = = =", ".toml", "not valid toml"),
        ("{", ".json", "not valid json"),
    ],
)
def test_invalid_rules_name_the_file(tmp_path: Path, text: str, suffix: str, match: str) -> None:
    path = tmp_path / f"rules{suffix}"
    path.write_text(text)
    with pytest.raises(RulesError, match=match) as exc:
        load_rules(path)
    assert str(path) in str(exc.value)


def test_unknown_preset_and_missing_rules_file(tmp_path: Path) -> None:
    with pytest.raises(RulesError, match="preset 'nope': unknown"):
        preset_rules("nope")
    with pytest.raises(RulesError, match="cannot read rules"):
        load_rules(tmp_path / "absent.toml")


def test_sessions_folder_must_exist(tmp_path: Path) -> None:
    with pytest.raises(ManifestError, match="not a folder of sessions"):
        build_manifest(tmp_path / "absent", preset_rules("paper"))
