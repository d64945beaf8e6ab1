"""The tissue contact model: Hunt-Crossley normal force, relaxation, materials, tangential."""

from __future__ import annotations

import numpy as np
import pytest

from acquisition.sim.tissue import (
    M1_STIFFNESS,
    TissueParameters,
    contact,
    draw_tissue,
    normal_force,
)
from schemas.conditions import Material

RATE_HZ = 1000.0


def _params(material: Material = Material.M1, **changes: float) -> TissueParameters:
    base = {
        "stiffness": M1_STIFFNESS,
        "maxwell_stiffness": 0.3 * M1_STIFFNESS,
        "relaxation_time_s": 1.5,
        "damping_per_mps": 0.3,
        "grasp_stiffness_n_per_m": 150.0,
        "friction_coefficient": 0.7,
        "presliding_stiffness_n_per_m": 500.0,
    }
    base.update(changes)
    return TissueParameters(material=material, **base)


def _ramp_hold(depth_m: float, ramp_s: float = 0.5, hold_s: float = 4.0) -> np.ndarray:
    t = np.arange(int((ramp_s + hold_s) * RATE_HZ)) / RATE_HZ
    return depth_m * np.clip(t / ramp_s, 0.0, 1.0)


def test_normal_force_grows_with_indentation() -> None:
    params = _params()
    slow = np.linspace(0.0, 0.009, 9000)  # 1 mm/s: quasi-static
    force = normal_force(params, slow, RATE_HZ)
    assert np.all(np.diff(force[1:]) > 0.0)
    # 8 N takes about 8 mm on M1.
    assert 0.006 < slow[np.searchsorted(force, 8.0)] < 0.009


def test_no_force_without_contact_and_never_pulling() -> None:
    params = _params()
    depth = np.concatenate(
        [_ramp_hold(0.006, 0.3, 0.5), np.linspace(0.006, 0.0, 30), np.zeros(500)]
    )
    force = normal_force(params, depth, RATE_HZ)
    assert np.all(force >= 0.0)
    assert np.all(force[depth == 0.0] == 0.0)


def test_held_indentation_relaxes_towards_the_equilibrium_branch() -> None:
    params = _params()
    depth = _ramp_hold(0.006)
    force = normal_force(params, depth, RATE_HZ)
    peak = force[int(0.5 * RATE_HZ)]
    end = force[-1]
    equilibrium = params.stiffness * 0.006**1.5
    assert end < peak * 0.95
    assert end == pytest.approx(equilibrium, rel=0.05)
    hold = force[int(0.6 * RATE_HZ) :]
    assert np.all(np.diff(hold) <= 1e-12)


def test_m2_is_stiffer_than_m1() -> None:
    rng_m1, rng_m2 = np.random.default_rng(1), np.random.default_rng(1)
    m1 = draw_tissue(rng_m1, Material.M1)
    m2 = draw_tissue(rng_m2, Material.M2)
    depth = _ramp_hold(0.004)
    f1 = normal_force(m1, depth, RATE_HZ)
    f2 = normal_force(m2, depth, RATE_HZ)
    assert np.all(f2[depth > 0] > 2.0 * f1[depth > 0])
    # The same force needs a smaller indentation on M2.
    d1 = (5.0 / m1.stiffness) ** (2 / 3)
    d2 = (5.0 / m2.stiffness) ** (2 / 3)
    assert d2 < 0.7 * d1


def test_grasp_spring_pulls_back_along_the_drag() -> None:
    params = _params()
    n = 1000
    tip = np.zeros((n, 3))
    tip[:, 2] = -0.002
    tip[:, 0] = np.linspace(0.0, 0.01, n)  # drag 10 mm in +x
    state = contact(params, tip, np.ones(n, dtype=bool), RATE_HZ)
    assert state.tangential_force_n[-1, 0] == pytest.approx(1.5, rel=1e-6)
    assert abs(state.tangential_force_n[-1, 1]) < 1e-12
    np.testing.assert_allclose(state.grasp_anchor_m[-1], [0.0, 0.0])
    assert state.force_stage_n[-1, 2] < 0.0  # the tool pushes the tissue down


def test_sliding_without_grasp_is_limited_by_coulomb_friction() -> None:
    params = _params()
    n = 1000
    tip = np.zeros((n, 3))
    tip[:, 2] = -0.004
    tip[:, 1] = np.linspace(0.0, 0.02, n)
    state = contact(params, tip, np.zeros(n, dtype=bool), RATE_HZ)
    size = np.linalg.norm(state.tangential_force_n, axis=1)
    assert np.all(size <= params.friction_coefficient * state.normal_force_n + 1e-9)
    # Once sliding, friction sits at its limit and opposes nothing but the tool's motion (+y).
    assert size[-1] == pytest.approx(params.friction_coefficient * state.normal_force_n[-1])
    assert state.tangential_force_n[-1, 1] > 0.0
