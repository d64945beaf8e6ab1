"""The split rules contract and the study's preset: counting the clips a set of rules takes."""

from __future__ import annotations

import pytest

from schemas.conditions import Configuration, Material, Tool
from schemas.errors import SchemaError
from schemas.manifest import Split, Trim
from schemas.split_rules import PAPER_RULES, SplitRules, split_preset


def test_paper_rules_count_42_clips_in_the_order_they_appear() -> None:
    counts = PAPER_RULES.clip_counts()
    assert PAPER_RULES.total_clips() == 42
    assert list(counts)[:4] == [
        (Configuration.C, Material.M1, Tool.T1),
        (Configuration.L2, Material.M1, Tool.T1),
        (Configuration.R2, Material.M1, Tool.T1),
        (Configuration.Z2, Material.M1, Tool.T1),
    ]
    assert counts[(Configuration.C, Material.M1, Tool.T1)] == 4 + 2 + 2
    assert counts[(Configuration.Z2, Material.M1, Tool.T1)] == 2 + 1 + 1
    assert counts[(Configuration.C, Material.M2, Tool.T1)] == 2
    assert counts[(Configuration.Z3, Material.M1, Tool.T1)] == 1


def test_paper_rules_trim_the_test_splits_only() -> None:
    assert PAPER_RULES.trim(Split.TEST_SEEN) == Trim(head_frames=80, tail_frames=10)
    assert PAPER_RULES.trim(Split.TEST_UNSEEN) == Trim(head_frames=80, tail_frames=10)
    assert PAPER_RULES.trim(Split.TRAIN) == Trim()


@pytest.mark.parametrize(
    "rule",
    [
        {"configurations": ["C"], "materials": ["M1"], "tools": ["T1"]},
        {"configurations": ["C"], "materials": ["M1", "M2"], "tools": ["T1"], "count": 1},
        {"materials": ["M1"], "tools": ["T1"], "count": 1},
        {"clips": ["C_M1_T1_01"]},
    ],
)
def test_rules_without_a_fixed_count_cannot_be_counted(rule: dict[str, object]) -> None:
    rules = SplitRules.model_validate({"splits": {"val": [rule]}})
    with pytest.raises(SchemaError, match="val rule 1"):
        rules.clip_counts()


def test_split_preset_returns_a_copy_and_rejects_unknown_names() -> None:
    copy = split_preset("paper")
    copy.splits[Split.TRAIN].clear()
    assert PAPER_RULES.splits[Split.TRAIN]
    with pytest.raises(SchemaError, match="'nope'"):
        split_preset("nope")
