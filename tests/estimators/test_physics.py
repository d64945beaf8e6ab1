"""The physics-based baseline recovers a known linear dynamics model and the tip force."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from estimators import kinematics, physics, physics_run
from estimators.errors import EstimatorError
from tests.estimators import fixtures_physics as fx


@pytest.fixture(scope="module")
def params() -> list[np.ndarray]:
    return fx.true_parameters(seed=3)


def _rows(clips: list[fx.ClipRows]) -> physics.ArmRows:
    return physics.arm_rows(fx.rows_table(clips), physics.PhysicsSettings())


def test_fit_recovers_known_parameters(params: list[np.ndarray]) -> None:
    clips = fx.clips_for(["C_M1_T1_00", "L2_M1_T1_00", "R2_M1_T1_00"], 300, params, seed=1)
    model = physics.fit(_rows(clips))
    for j in range(kinematics.N_ARM):
        np.testing.assert_allclose(model.theta(j), params[j], atol=2e-3)
    # Free-space rows only: the contact half (Jᵀ·F in the efforts) did not bias the fit.
    assert model.fit_info["free_rows"] == 3 * 150
    np.testing.assert_allclose(model.frame, np.eye(3), atol=1e-4)


def test_estimate_recovers_tip_force_on_new_clips(params: list[np.ndarray]) -> None:
    model = physics.fit(_rows(fx.clips_for(["C_M1_T1_00", "C_M1_T1_01"], 300, params, seed=2)))
    test = _rows(fx.clips_for(["L1_M1_T1_00"], 200, params, seed=9))
    est = physics.estimate(model, test)
    # float32 storage of the shards limits the agreement.
    np.testing.assert_allclose(est, test.force_n, atol=5e-3)
    assert np.abs(test.force_n).max() > 1.0


def test_frame_map_finds_a_sign_flip(params: list[np.ndarray]) -> None:
    rng = np.random.default_rng(4)
    flip = -np.eye(3)
    clips = [fx.synthetic_clip("C_M1_T1_00", 300, params, rng, frame_map=flip)]
    model = physics.fit(_rows(clips))
    np.testing.assert_allclose(model.frame, flip, atol=1e-4)
    rotation_only = physics.fit(_rows(clips), physics.PhysicsSettings(frame_map="rotation"))
    assert np.linalg.det(rotation_only.frame) == pytest.approx(1.0)


def test_dvrk_estimate_mapped_to_sensor_frame(params: list[np.ndarray]) -> None:
    rows = _rows(fx.clips_for(["C_M1_T1_00"], 300, params, seed=5))
    frame = physics.fit_dvrk_frame_map(rows)
    est = physics.dvrk_estimate(rows, frame)
    # The fixture's dVRK estimate is the body force plus 0.3 N on every axis.
    body = rows.dvrk_force_n - 0.3
    np.testing.assert_allclose(frame, np.eye(3), atol=0.05)
    expected = kinematics.body_to_base(body, rows.quaternion_xyzw)
    assert np.sqrt(np.mean((est - expected) ** 2)) < 0.6


def test_run_dir_round_trip(tmp_path: Path, params: list[np.ndarray]) -> None:
    root = fx.write_dataset(
        tmp_path / "ds",
        {
            "train": fx.clips_for(["C_M1_T1_00", "L2_M1_T1_00"], 240, params, seed=6),
            "test_seen": fx.clips_for(["C_M1_T1_05"], 200, params, seed=7),
        },
    )
    model = physics.fit_dataset(root)
    run = tmp_path / "run"
    physics_run.save_run(model, run)
    assert physics_run.is_physics_run(run)
    again = physics_run.load_run(run)
    assert again.parameters == model.parameters
    assert again.frame_matrix == model.frame_matrix
    pred = physics.predict(again, root, "test_seen")
    assert pred.force_n.shape == (200, 3)
    assert set(pred.condition.tolist()) == {"C"}


def test_load_run_errors_name_the_file(tmp_path: Path) -> None:
    (tmp_path / physics_run.PHYSICS_FILE).write_text('{"kind": "physics", "version": 1}')
    with pytest.raises(EstimatorError, match=r"physics\.json"):
        physics_run.load_run(tmp_path)


def test_too_few_free_rows_is_an_error(params: list[np.ndarray]) -> None:
    rng = np.random.default_rng(8)
    clip = fx.synthetic_clip("C_M1_T1_00", 40, params, rng, contact_fraction=1.0)
    with pytest.raises(EstimatorError, match="free-space rows"):
        physics.fit(_rows([clip]))


def test_acceleration_uses_the_clip_timestamps() -> None:
    t = np.arange(300) / 30.0
    qd = np.column_stack([np.sin(t), 2 * t])
    qdd = kinematics.joint_acceleration(qd, t, lowpass_hz=5.0, order=4)
    np.testing.assert_allclose(qdd[10:-10, 0], np.cos(t[10:-10]), atol=2e-3)
    np.testing.assert_allclose(qdd[10:-10, 1], 2.0, atol=1e-3)


def test_ridge_fit_stays_close(params: list[np.ndarray]) -> None:
    clips = fx.clips_for(["C_M1_T1_00", "L2_M1_T1_00"], 300, params, seed=12)
    plain = physics.fit(_rows(clips))
    ridge = physics.fit(_rows(clips), physics.PhysicsSettings(ridge=1e-8))
    for j in range(kinematics.N_ARM):
        np.testing.assert_allclose(ridge.theta(j), plain.theta(j), atol=5e-2)
    strong = physics.fit(_rows(clips), physics.PhysicsSettings(ridge=1e3))
    # A strong penalty shrinks the fit: it explains the free-space efforts less well.
    assert strong.fit_info["residual_rms"][0] > 10 * plain.fit_info["residual_rms"][0]


def test_regressor_sizes_match_feature_names() -> None:
    n = 5
    q, qd, qdd = np.zeros((n, 7)), np.zeros((n, 7)), np.zeros((n, 6))
    for j in range(kinematics.N_ARM):
        phi = kinematics.regressor(q, qd, qdd, j, 0.01)
        assert phi.shape == (n, len(kinematics.feature_names(j)))
    with pytest.raises(EstimatorError, match="7 joint velocities"):
        kinematics.regressor(q, qd[:, :6], qdd, 0, 0.01)
