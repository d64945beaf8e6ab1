"""simulate_clip end to end: determinism, stream rates, clocks, efforts and the dVRK estimate."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from acquisition.sim import SimulatedClip, SimulationError, simulate_clip
from acquisition.sim import dynamics as dyn_mod
from acquisition.sim.operator import REST_HEIGHT_M
from schemas.conditions import ClipName, Tool

SECONDS = 8.0
SIZE = (64, 36)


def _clip(name: str, seed: int) -> SimulatedClip:
    return simulate_clip(ClipName.parse(name), seed=seed, clip_seconds=SECONDS, image_size=SIZE)


@pytest.fixture(scope="module")
def clip() -> SimulatedClip:
    return _clip("C_M1_T1_00", 5)


def _arrays(c: SimulatedClip) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    for part in ("contact", "force", "psm", "camera"):
        for f in dataclasses.fields(getattr(c, part)):
            out[f"{part}.{f.name}"] = getattr(getattr(c, part), f.name)
    return out


def test_same_inputs_give_identical_arrays(clip: SimulatedClip) -> None:
    again = _clip("C_M1_T1_00", 5)
    a, b = _arrays(clip), _arrays(again)
    assert a.keys() == b.keys()
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    assert clip.truth == again.truth
    assert clip.geometry == again.geometry
    np.testing.assert_array_equal(clip.render(5), again.render(5))


@pytest.mark.parametrize("other", [("C_M1_T1_00", 6), ("C_M1_T1_01", 5)])
def test_other_seed_or_clip_gives_another_clip(clip: SimulatedClip, other: tuple[str, int]) -> None:
    different = _clip(*other)
    assert not np.array_equal(clip.contact.force_n, different.contact.force_n)
    assert different.truth.start_time_ns != clip.truth.start_time_ns
    assert different.truth.clocks["psm"] != clip.truth.clocks["psm"]


def test_stream_rates_and_shapes(clip: SimulatedClip) -> None:
    for stream, rate in ((clip.force, 1000.0), (clip.psm, 200.0), (clip.camera, 30.0)):
        n = stream.t_s.shape[0]
        assert abs(n - rate * SECONDS) <= 2
        assert np.all(np.diff(stream.t_s) > 0.0)
        assert np.median(np.diff(stream.t_s)) == pytest.approx(1.0 / rate, rel=1e-3)
        assert stream.t_s[0] >= 0.0 and stream.t_s[-1] < SECONDS
    n = clip.force.t_s.shape[0]
    assert clip.force.force_n.shape == (n, 3) and clip.force.torque_nm.shape == (n, 3)
    assert np.all(np.diff(clip.force.ft_sequence) == 1)
    assert np.all(clip.force.status == 0)
    m = clip.psm.t_s.shape[0]
    for name in ("measured_position", "measured_effort", "setpoint_position", "setpoint_effort"):
        assert getattr(clip.psm, name).shape == (m, 6)
    assert clip.psm.jaw_measured_effort.shape == (m,)
    assert clip.psm.jacobian.shape == (m, 6, 6)
    assert clip.psm.wrench_estimate.shape == (m, 6)
    np.testing.assert_allclose(np.linalg.norm(clip.psm.tip_orientation_xyzw, axis=1), 1.0)
    assert clip.contact.t_s.shape[0] == int(SECONDS * 1000) + 1
    assert clip.contact.force_n.shape == (clip.contact.t_s.shape[0], 3)
    frame = clip.render(0)
    assert frame.shape == (SIZE[1], SIZE[0], 3) and frame.dtype == np.uint8
    assert clip.geometry.image_width == SIZE[0] and clip.geometry.image_height == SIZE[1]


def test_device_clocks_follow_the_truth(clip: SimulatedClip) -> None:
    start = clip.truth.start_time_ns
    for key, stream in (("force_sensor", clip.force), ("psm", clip.psm), ("camera", clip.camera)):
        truth = clip.truth.clocks[key]
        expected = truth.offset_s + (1.0 + truth.drift_ppm * 1e-6) * stream.t_s
        np.testing.assert_allclose(stream.device_time_s, expected, rtol=0, atol=1e-9)
        delay_ns = stream.host_receive_ns - (start + np.round(stream.t_s * 1e9)).astype(np.int64)
        assert np.all(delay_ns >= 0), key
        assert np.all(np.diff(stream.host_receive_ns) >= 0), key
        assert np.median(delay_ns) * 1e-9 < truth.delay_mean_s * 3 + 1e-4
    # The force sensor's time is its sample counter over its rate.
    np.testing.assert_array_equal(clip.force.device_time_s, clip.force.ft_sequence / 1000.0)
    assert 0.0 < clip.truth.clocks["camera"].delay_mean_s < 0.05


def test_clip_starts_and_ends_at_the_same_rest_pose(clip: SimulatedClip) -> None:
    tip = clip.psm.tip_position_m
    np.testing.assert_allclose(tip[0], tip[-1], atol=2e-5)
    first, last = clip.scene(0), clip.scene(clip.camera.t_s.shape[0] - 1)
    np.testing.assert_allclose(first.tip_position_m, last.tip_position_m, atol=2e-5)
    assert first.tip_position_m[2] == pytest.approx(REST_HEIGHT_M, abs=1e-4)
    assert first.indentation_m == 0.0 and first.normal_force_n == 0.0


def test_contact_truth_and_sensor(clip: SimulatedClip) -> None:
    fz = clip.contact.force_n[:, 2]
    assert fz.min() < -0.8  # at least one press
    assert fz.max() <= 0.0  # the tool only pushes
    # Torque about the sensor origin is r × F with r from the sensor origin to the contact.
    f, tq = clip.contact.force_n, clip.contact.torque_nm
    np.testing.assert_allclose(np.einsum("ij,ij->i", f, tq), 0.0, atol=1e-9)
    measured = clip.force.force_n
    truth = np.column_stack(
        [np.interp(clip.force.t_s, clip.contact.t_s, f[:, j]) for j in range(3)]
    )
    err = measured - truth
    assert 0.002 < float(np.std(err[:, 0])) < 0.02
    assert float(np.abs(err.mean(axis=0)).max()) < 0.05


def _base_force(c: SimulatedClip) -> np.ndarray:
    return np.column_stack(
        [np.interp(c.psm.t_s, c.contact.t_s, c.contact.force_n[:, j]) for j in range(3)]
    )


def _tip_rotations(c: SimulatedClip) -> np.ndarray:
    """(n, 3, 3) tool-tip rotations from the reported quaternions (x, y, z, w)."""
    x, y, z, w = c.psm.tip_orientation_xyzw.T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=1,
    )


def _body_force(c: SimulatedClip) -> np.ndarray:
    """The true contact force in the tool-tip (body) frame at the PSM's samples."""
    return np.einsum("nji,nj->ni", _tip_rotations(c), _base_force(c))


def test_efforts_carry_the_contact_force(clip: SimulatedClip) -> None:
    force = _base_force(clip)
    # The effort the contact adds is Jᵀ·F_body (linear rows of the body Jacobian).
    load = np.einsum("nji,nj->ni", clip.psm.jacobian[:, :3, :], _body_force(clip))
    pressing = np.abs(force[:, 2]) > 1.0
    resting = np.abs(force).max(axis=1) == 0.0
    assert pressing.any() and resting.any()
    insertion = clip.psm.measured_effort[:, 2]
    assert np.corrcoef(insertion, load[:, 2])[0, 1] > 0.8
    # Pressing changes the insertion effort by about the load it adds.
    shift = insertion[pressing].mean() - insertion[resting].mean()
    assert shift == pytest.approx(load[pressing, 2].mean(), rel=0.35)
    np.testing.assert_array_less(
        np.abs(clip.psm.measured_effort).max(axis=0), [4.97, 4.97, 14.81, 0.33, 0.25, 0.20]
    )


def test_dvrk_wrench_estimate_is_biased_but_correlated(clip: SimulatedClip) -> None:
    truth = _body_force(clip)
    estimate = clip.psm.wrench_estimate[:, :3]
    err = estimate - truth
    # Along the tool's z axis (the jaws, close to the shaft) it follows the force ...
    assert np.corrcoef(estimate[:, 2], truth[:, 2])[0, 1] > 0.7
    # ... with a bias (uncompensated insertion friction offset, gravity model error) ...
    assert abs(err[:, 2].mean()) > 0.2
    # ... and errors far above the force sensor's 3 mN on every axis.
    assert np.all(np.sqrt(np.mean(err**2, axis=0)) > 0.2)


def test_rejects_bad_arguments() -> None:
    name = ClipName.parse("C_M1_T1_00")
    with pytest.raises(SimulationError, match="clip_seconds"):
        simulate_clip(name, seed=1, clip_seconds=0.1, image_size=SIZE)
    with pytest.raises(SimulationError, match="image_size"):
        simulate_clip(name, seed=1, clip_seconds=SECONDS, image_size=(0, 10))


def _scene_stiffness(c: SimulatedClip) -> float:
    """Median F_n / δ^1.5 over the frames with a clear press."""
    scenes = [c.scene(i) for i in range(c.camera.t_s.shape[0])]
    ratios = [s.normal_force_n / s.indentation_m**1.5 for s in scenes if s.indentation_m > 1e-3]
    assert ratios, "no press in the clip"
    return float(np.median(ratios))


def test_m2_presses_less_deep_for_its_force(clip: SimulatedClip) -> None:
    stiffer = _clip("C_M2_T1_00", 5)
    assert _scene_stiffness(stiffer) > 2.0 * _scene_stiffness(clip)
    assert stiffer.truth.parameters["tissue_material"] == "M2"


@pytest.mark.parametrize("name", ["L3_M1_T2_00", "R3_M2_T1_00", "Z3_M1_T1_00"])
def test_every_corner_of_the_rig_is_reachable(name: str) -> None:
    c = _clip(name, 2)
    limits = np.array([[-4.712, -0.925, 0.0], [4.712, 0.925, 0.24]])
    q = c.psm.measured_position[:, :3]
    assert np.all(q >= limits[0]) and np.all(q <= limits[1])
    assert q[:, 2].min() > 0.09 and q[:, 2].max() < 0.2
    shift, drop = {"L3": (0.04, 0.0), "R3": (-0.04, 0.0), "Z3": (0.0, 0.01905)}[name[:2]]
    assert c.geometry.robot_base_offset_m == pytest.approx([shift, 0.0, 0.0])
    assert c.geometry.stage_drop_m == pytest.approx(drop)


def test_reported_joint_positions_carry_the_sessions_calibration_offset(
    clip: SimulatedClip,
) -> None:
    """The dVRK's encoders are homed per session: a constant offset, a few mm at most."""
    offsets = np.array([clip.truth.parameters[f"arm_encoder_offset_q{j}"] for j in range(1, 7)])
    assert 0.0 < abs(offsets[2]) <= 0.003  # insertion, m (2σ of 1.5 mm)
    again = _clip("C_M1_T1_01", 5)
    other = np.array([again.truth.parameters[f"arm_encoder_offset_q{j}"] for j in range(1, 7)])
    assert not np.allclose(offsets, other)  # it differs from session to session
    # The first and last samples sit at the same rest pose: the offset is constant in a clip.
    q = clip.psm.measured_position
    np.testing.assert_allclose(q[0, :3], q[-1, :3], atol=2e-4)


def test_reported_efforts_carry_the_arms_current_sensing_scale(
    clip: SimulatedClip, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Efforts are reported through nominal torque constants: scaled per joint, per arm."""
    scale = np.array([clip.truth.parameters[f"arm_effort_scale_q{j}"] for j in range(1, 7)])
    nominal = np.asarray(dyn_mod.EFFORT_SCALE[Tool.T1])
    np.testing.assert_allclose(scale, nominal, rtol=2.5 * dyn_mod.EFFORT_SCALE_DRIFT)
    assert np.abs(scale - 1.0).min() > 0.03
    draw = dyn_mod.draw_dynamics

    def unscaled(rng: np.random.Generator, tool: Tool) -> dyn_mod.ArmDynamics:
        return dataclasses.replace(draw(rng, tool), effort_scale=(1.0,) * 6)

    monkeypatch.setattr(dyn_mod, "draw_dynamics", unscaled)
    exact = _clip("C_M1_T1_00", 5)
    # Same draws otherwise: the difference is (scale - 1) times the delivered effort.
    delivered = exact.psm.measured_effort
    np.testing.assert_allclose(
        clip.psm.measured_effort - delivered, (scale - 1.0) * delivered, atol=0.03
    )
    assert np.abs(clip.psm.measured_effort[:, 2] - delivered[:, 2]).max() > 0.1
