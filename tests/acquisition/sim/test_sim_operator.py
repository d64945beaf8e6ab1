"""The simulated operator's action sequence: every clip long enough palpates and pulls."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from acquisition.sim.operator import OPENING_ACTIONS, plan_operator
from acquisition.sim.tissue import draw_tissue
from schemas.conditions import Material


@pytest.mark.parametrize("material", [Material.M1, Material.M2])
def test_a_clip_opens_with_a_palpation_and_a_pull(material: Material) -> None:
    tissue = draw_tissue(np.random.default_rng(0), material)
    for seed in range(20):
        plan = plan_operator(
            np.random.default_rng(seed),
            14.0,
            1000.0,
            tissue.instantaneous_stiffness,
            tissue.grasp_stiffness_n_per_m,
        )
        kinds = [a[0] for a in plan.actions]
        assert tuple(kinds[:2]) == OPENING_ACTIONS == ("palpate", "pull")
        # the pull is the only time the jaws hold the tissue, and it does hold it
        _, start, end = plan.actions[1]
        held = plan.grasped[(plan.t_s >= start) & (plan.t_s <= end)]
        assert held.any()
        assert not plan.grasped[plan.t_s < start].any()
        # actions follow each other inside the clip
        spans = [(a[1], a[2]) for a in plan.actions]
        assert all(e1 <= s2 for (_, e1), (s2, _) in itertools.pairwise(spans))
        assert spans[-1][1] <= 14.0


def test_a_clip_too_short_for_a_pull_still_palpates() -> None:
    tissue = draw_tissue(np.random.default_rng(0), Material.M1)
    kinds = [
        [
            a[0]
            for a in plan_operator(
                np.random.default_rng(seed),
                8.0,
                1000.0,
                tissue.instantaneous_stiffness,
                tissue.grasp_stiffness_n_per_m,
            ).actions
        ]
        for seed in range(10)
    ]
    assert all(k and k[0] == "palpate" for k in kinds)
