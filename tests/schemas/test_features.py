from __future__ import annotations

from schemas.features import (
    ABLATION_INDICES,
    FORCE_GROUP,
    KINEMATIC_GROUP,
    N_STATE,
    SLICES,
    STATE_FEATURES,
    Ablation,
)


def test_fifty_four_unique_names_in_contract_order() -> None:
    assert N_STATE == 54
    assert len(set(STATE_FEATURES)) == 54
    assert STATE_FEATURES[:7] == ("px", "py", "pz", "qx", "qy", "qz", "qw")
    assert STATE_FEATURES[13] == "q1" and STATE_FEATURES[19] == "q7"
    assert STATE_FEATURES[27] == "tq1" and STATE_FEATURES[34] == "q1d"
    assert STATE_FEATURES[41] == "tq1d" and STATE_FEATURES[48:] == (
        "psm_fx",
        "psm_fy",
        "psm_fz",
        "psm_tx",
        "psm_ty",
        "psm_tz",
    )


def test_slices_tile_the_vector() -> None:
    covered = sorted(i for s in SLICES.values() for i in range(s.start, s.stop))
    assert covered == list(range(54))


def test_ablation_groups_follow_the_study() -> None:
    names_k = {STATE_FEATURES[i] for i in KINEMATIC_GROUP}
    names_f = {STATE_FEATURES[i] for i in FORCE_GROUP}
    # q_des is zeroed in both ablations.
    assert {f"q{j}d" for j in range(1, 8)} <= names_k & names_f
    assert "px" in names_k and "px" not in names_f
    assert "tq3" in names_f and "tq3" not in names_k
    assert "psm_fz" in names_f
    assert names_k | names_f == set(STATE_FEATURES)
    assert ABLATION_INDICES[Ablation.FORCE] == FORCE_GROUP
