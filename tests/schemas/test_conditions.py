from __future__ import annotations

import pytest

from schemas.conditions import ClipName, Condition, Configuration, Material, Tool, condition_of
from schemas.errors import SchemaError


def test_parse_round_trips_the_canonical_name() -> None:
    clip = ClipName.parse("L2_M1_T1_07")
    assert (clip.configuration, clip.material, clip.tool, clip.index) == (
        Configuration.L2,
        Material.M1,
        Tool.T1,
        7,
    )
    assert clip.name == "L2_M1_T1_07"
    assert str(ClipName.parse("Z3_M1_T1_123")) == "Z3_M1_T1_123"


@pytest.mark.parametrize(
    "bad", ["C_M1_T1", "C_M1_T1_3", "X_M1_T1_01", "C_M3_T1_01", "C_M1_T9_01", "c_m1_t1_01", ""]
)
def test_bad_names_are_refused_with_the_name(bad: str) -> None:
    with pytest.raises(SchemaError, match="clip name"):
        ClipName.parse(bad)


@pytest.mark.parametrize(
    ("name", "condition"),
    [
        ("C_M1_T1_01", Condition.C),
        ("R3_M1_T1_02", Condition.R3),
        ("C_M2_T1_01", Condition.UNSEEN_MATERIAL),
        ("C_M1_T2_01", Condition.UNSEEN_TOOL),
    ],
)
def test_condition(name: str, condition: Condition) -> None:
    assert ClipName.parse(name).condition is condition


def test_unseen_material_wins_over_tool() -> None:
    assert condition_of(Configuration.C, Material.M2, Tool.T2) is Condition.UNSEEN_MATERIAL


def test_clip_field_accepts_strings_in_models() -> None:
    from schemas.manifest import ManifestSource

    src = ManifestSource(clip="C_M1_T1_01", path="a/C_M1_T1_01.mcap", sha256="0" * 64)  # type: ignore[arg-type]
    assert src.clip.index == 1
