"""One simulated clip, end to end: operator → kinematics → contact → dynamics → devices.

The physics runs on a uniform 1 kHz grid of true host time over ``[0, clip_seconds]``; each
device then samples it at its own instants (linear interpolation between physics samples),
adds its own noise and stamps its own clock. The camera's scene is rebuilt from the physics at
each frame's true exposure time, and rendered only when asked.

Randomness: one stream per part (``acquisition.sim.seeding``) from ``(seed, clip name)``, so a
clip is a pure function of ``(clip, seed, clip_seconds, image_size)``.
"""

from __future__ import annotations

import threading

import numpy as np
import numpy.typing as npt

from acquisition import kinematics as kin_mod
from acquisition.sim import clocks as clk
from acquisition.sim import dynamics as dyn_mod
from acquisition.sim import sensor as sensor_mod
from acquisition.sim import tissue as tissue_mod
from acquisition.sim.camera import SimCamera
from acquisition.sim.clip import (
    CameraStream,
    ContactTruth,
    ForceStream,
    PsmStream,
    SimulatedClip,
)
from acquisition.sim.errors import SimulationError
from acquisition.sim.operator import OperatorPlan, plan_operator
from acquisition.sim.render_tool_plan import ToolPlan
from acquisition.sim.rig import rig_layout
from acquisition.sim.scenes import Physics, SceneTrack
from acquisition.sim.scenes import interp_columns as _interp
from acquisition.sim.seeding import rng_for, stream_key
from schemas.conditions import ClipName
from schemas.rotations import matrix_to_quaternion
from schemas.session import RigGeometry, SimulationTruth

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]

PHYSICS_RATE_HZ = 1000.0
FORCE_RATE_HZ = 1000.0
PSM_RATE_HZ = 200.0
CAMERA_RATE_HZ = 30.0
PSM_JITTER_S = 5e-5
CAMERA_JITTER_S = 3e-4
#: Shortest clip that fits the rest pose, one action and the return.
MIN_CLIP_SECONDS = 1.0
#: Session start times are drawn in 2024 (UNIX s), so they are plausible and deterministic.
_START_EPOCH_S = 1_704_067_200
_YEAR_S = 365 * 86_400


def _shift(grid: F64, values: F64, lead_s: float) -> F64:
    """``values`` advanced by ``lead_s``: the value at ``t + lead_s`` (held at the end)."""
    return _interp(grid, values, grid + lead_s)


def _ns(start_ns: int, t_s: F64) -> I64:
    return (start_ns + np.round(t_s * 1e9)).astype(np.int64)


def simulate_clip(
    clip: ClipName,
    *,
    seed: int,
    clip_seconds: float = 120.0,
    image_size: tuple[int, int] = (960, 540),
) -> SimulatedClip:
    """Simulate one clip of the rig: all device streams, the truth, and a frame renderer.

    ``image_size`` is (width, height) in pixels. Deterministic: the same arguments give
    identical arrays; different seeds or clip names give different clips.
    """
    width, height = _checked_size(clip, clip_seconds, image_size)
    name = clip.name

    layout = rig_layout(clip.configuration)
    kin = kin_mod.tool_kinematics(clip.tool)
    tissue = tissue_mod.draw_tissue(rng_for(seed, name, "tissue"), clip.material)
    arm = dyn_mod.draw_dynamics(rng_for(seed, name, "dynamics"), clip.tool)
    plan = plan_operator(
        rng_for(seed, name, "operator"),
        clip_seconds,
        PHYSICS_RATE_HZ,
        tissue.instantaneous_stiffness,
        tissue.grasp_stiffness_n_per_m,
    )
    grid = plan.t_s
    touch = tissue_mod.contact(tissue, plan.tip_stage_m, plan.grasped, PHYSICS_RATE_HZ)
    try:
        q = kin_mod.inverse_position(kin, layout.stage_to_base(plan.tip_stage_m), plan.wrist_rad)
    except kin_mod.KinematicsError as exc:
        raise SimulationError(f"clip {name}: {exc}") from exc

    # The tool pushes on the tissue with F (stage = base axes); in the tip frame that is Rᵀ·F.
    rot = kin_mod.tip_rotation(kin_mod.frame_chain(kin, q))
    force_stage = touch.force_stage_n
    wrench_body = np.zeros((grid.shape[0], 6))
    wrench_body[:, :3] = np.einsum("nji,nj->ni", rot, force_stage)
    efforts = dyn_mod.joint_efforts(
        kin, arm, q, plan.jaw_rad, plan.jaw_setpoint_rad, wrench_body, PHYSICS_RATE_HZ
    )

    # Tracking controller: the setpoint leads by the servo lag and carries the load deflection.
    stiffness = np.asarray(arm.servo_stiffness)
    q_sp = (
        _shift(grid, q, arm.servo_lag_s)
        + (efforts.delivered - efforts.gravity_model) / (stiffness[:6])
    )
    jaw_sp = _shift(grid, plan.jaw_setpoint_rad, arm.servo_lag_s)
    qd_sp = np.gradient(q_sp, axis=0) * PHYSICS_RATE_HZ
    jawd_sp = np.gradient(jaw_sp) * PHYSICS_RATE_HZ

    # Contact truth in the sensor frame: the force acts where the tip meets the tissue.
    point = plan.tip_stage_m.copy()
    point[:, 2] = np.minimum(point[:, 2], 0.0)
    true_force, true_torque = sensor_mod.contact_wrench_sensor(
        force_stage, point, layout.sensor_origin_stage_m
    )
    contact_truth = ContactTruth(t_s=grid.copy(), force_n=true_force, torque_nm=true_torque)

    clock_rng = rng_for(seed, name, "clocks")
    clocks = clk.draw_clocks(clock_rng, FORCE_RATE_HZ)
    start_ns = _start_time_ns(seed, name)
    force = _force_stream(
        rng_for(seed, name, "sensor"),
        clocks.force_sensor,
        clock_rng,
        clip_seconds,
        start_ns,
        contact_truth,
    )

    # PSM.
    _, t_psm = clk.ticks(clocks.psm, PSM_RATE_HZ, clip_seconds, clock_rng, PSM_JITTER_S)
    psm = _psm_stream(
        rng_for(seed, name, "psm"),
        kin,
        arm,
        grid,
        t_psm,
        q,
        efforts,
        q_sp,
        qd_sp,
        plan,
        jaw_sp,
        jawd_sp,
        _ns(start_ns, clocks.psm.receive_times(clock_rng, t_psm)),
        clocks.psm.device_time(t_psm),
    )

    # Camera timing.
    _, t_cam = clk.ticks(clocks.camera, CAMERA_RATE_HZ, clip_seconds, clock_rng, CAMERA_JITTER_S)
    camera_stream = CameraStream(
        t_s=t_cam,
        host_receive_ns=_ns(start_ns, clocks.camera.receive_times(clock_rng, t_cam)),
        device_time_s=clocks.camera.device_time(t_cam),
        frame_index=np.arange(t_cam.shape[0], dtype=np.int64),
    )

    camera = SimCamera(
        clip.configuration,
        clip.material,
        clip.tool,
        width,
        height,
        stream_key(seed, name, "camera") % (2**31),
    )
    geometry = RigGeometry(
        camera_pose=camera.pose,
        camera_focal_px=float(camera.focal_px),
        image_width=width,
        image_height=height,
        robot_base_offset_m=[float(v) for v in layout.base_shift_m],
        stage_drop_m=float(layout.stage_drop_m),
        tissue_crop_box=camera.crop_box,
    )

    parameters: dict[str, float | str] = {
        "physics_rate_hz": PHYSICS_RATE_HZ,
        "force_rate_hz": FORCE_RATE_HZ,
        "psm_rate_hz": PSM_RATE_HZ,
        "camera_rate_hz": CAMERA_RATE_HZ,
        "force_first_sequence": float(clocks.force_first_sequence),
        "camera_exposure_delay_s": clocks.camera.fixed_delay_s,
        "psm_jitter_s": PSM_JITTER_S,
        "camera_jitter_s": CAMERA_JITTER_S,
        "tissue_centre_base_x_m": float(layout.tissue_centre_base_m[0]),
        "tissue_centre_base_y_m": float(layout.tissue_centre_base_m[1]),
        "tissue_centre_base_z_m": float(layout.tissue_centre_base_m[2]),
        "sensor_noise_n": sensor_mod.FORCE_NOISE_N,
        "actions": float(len(plan.actions)),
        "action_sequence": ";".join(f"{k}:{a:.3f}-{b:.3f}" for k, a, b in plan.actions),
        **tissue.as_parameters(),
        **arm.as_parameters(),
    }
    truth = SimulationTruth(
        seed=seed,
        clip_seconds=clip_seconds,
        start_time_ns=start_ns,
        clocks=clocks.truths(),
        parameters=parameters,
    )
    physics = Physics(
        grid=grid, rate_hz=PHYSICS_RATE_HZ, plan=plan, q=q, contact=touch, layout=layout
    )
    scene = SceneTrack(clip, kin, physics, t_cam)

    render = _FrameRenderer(camera, scene, layout.rcm_stage_m)

    return SimulatedClip(
        clip=clip,
        truth=truth,
        geometry=geometry,
        contact=contact_truth,
        force=force,
        psm=psm,
        camera=camera_stream,
        scene=scene,
        render=render,
    )


#: Frames whose instrument is planned together: numpy's per-call cost spread over many frames,
#: while the first frame of a live playback waits for a block's plan only, not the clip's.
PLAN_BLOCK_FRAMES = 256


class _FrameRenderer:
    """``render(i)``: camera frame ``i`` of a clip, the instrument's drawing planned for
    ``PLAN_BLOCK_FRAMES`` frames at once when the first of them is asked for (thread-safe:
    frames render on several threads)."""

    def __init__(self, camera: SimCamera, scenes: SceneTrack, rcm_m: F64) -> None:
        self._camera = camera
        self._scenes = scenes
        self._rcm = rcm_m
        self._plans: dict[int, ToolPlan] = {}
        self._lock = threading.Lock()

    def _tool_plan(self, block: int) -> ToolPlan:
        with self._lock:
            plan = self._plans.get(block)
            if plan is None:
                f = self._scenes.frames
                rows = slice(block * PLAN_BLOCK_FRAMES, (block + 1) * PLAN_BLOCK_FRAMES)
                plan = self._camera.plan_tool(f.tip[rows], f.rotation[rows], self._rcm, f.jaw[rows])
                self._plans[block] = plan
            return plan

    def __call__(self, i: int) -> npt.NDArray[np.uint8]:
        scene = self._scenes(i)
        block, k = divmod(i, PLAN_BLOCK_FRAMES)
        return np.asarray(self._camera.render(scene, i, self._tool_plan(block), k), np.uint8)


def _checked_size(
    clip: ClipName, clip_seconds: float, image_size: tuple[int, int]
) -> tuple[int, int]:
    """``image_size`` as (width, height) ints, once the clip's length and size are valid."""
    if not np.isfinite(clip_seconds) or clip_seconds < MIN_CLIP_SECONDS:
        raise SimulationError(
            f"clip {clip.name}: clip_seconds must be at least {MIN_CLIP_SECONDS}, "
            f"got {clip_seconds}"
        )
    width, height = (int(v) for v in image_size)
    if width <= 0 or height <= 0:
        raise SimulationError(f"clip {clip.name}: image_size must be positive, got {image_size}")
    return width, height


def _start_time_ns(seed: int, name: str) -> int:
    """The session's start (ns since the Unix epoch): a random instant within a year."""
    start_rng = rng_for(seed, name, "start_time")
    return (_START_EPOCH_S + int(start_rng.integers(0, _YEAR_S))) * 1_000_000_000 + int(
        start_rng.integers(0, 1_000_000_000)
    )


def _force_stream(
    rng: np.random.Generator,
    clock: clk.DeviceClock,
    clock_rng: np.random.Generator,
    clip_seconds: float,
    start_ns: int,
    truth: ContactTruth,
) -> ForceStream:
    """What the force sensor reports: the contact wrench ``truth`` (sensor frame, on the
    physics grid) measured at its own ticks, stamped on receipt by the host."""
    seq, t_force = clk.ticks(clock, FORCE_RATE_HZ, clip_seconds)
    reading = sensor_mod.measure(
        rng,
        t_force,
        _interp(truth.t_s, truth.force_n, t_force),
        _interp(truth.t_s, truth.torque_nm, t_force),
    )
    return ForceStream(
        t_s=t_force,
        host_receive_ns=_ns(start_ns, clock.receive_times(clock_rng, t_force)),
        device_time_s=seq / FORCE_RATE_HZ,
        ft_sequence=seq.astype(np.int64),
        force_n=reading.force_n,
        torque_nm=reading.torque_nm,
        status=np.zeros(seq.shape[0], dtype=np.int64),
    )


def _psm_stream(
    rng: np.random.Generator,
    kin: kin_mod.ToolKinematics,
    arm: dyn_mod.ArmDynamics,
    grid: F64,
    t: F64,
    q: F64,
    efforts: dyn_mod.JointEfforts,
    q_sp: F64,
    qd_sp: F64,
    plan: OperatorPlan,
    jaw_sp: F64,
    jawd_sp: F64,
    receive_ns: I64,
    device_time_s: F64,
) -> PsmStream:
    """What the dVRK reports at its sample instants ``t`` (n,)."""
    n = t.shape[0]
    pos_noise = np.asarray(arm.position_noise)
    vel_noise = np.asarray(arm.velocity_noise)
    eff_noise = np.asarray(arm.effort_noise)
    # The arm reports positions through its (mis)calibrated encoders: a constant offset.
    offset = np.asarray(arm.encoder_offset)
    q_m = _interp(grid, q, t) + offset + rng.normal(0.0, 1.0, (n, 6)) * pos_noise[:6]
    qd_m = _interp(grid, efforts.velocity, t) + rng.normal(0.0, 1.0, (n, 6)) * vel_noise[:6]
    # Efforts are reported through the current sensing's scale (ArmDynamics.effort_scale).
    delivered = _interp(grid, efforts.delivered, t) * np.asarray(arm.effort_scale)
    tau_m = delivered + rng.normal(0.0, 1.0, (n, 6)) * eff_noise[:6]
    tau_sp = delivered + rng.normal(0.0, 1.0, (n, 6)) * eff_noise[:6] * 0.3
    jaw_delivered = np.interp(t, grid, efforts.jaw_delivered)
    jaw_m = np.interp(t, grid, plan.jaw_rad) + rng.normal(0.0, pos_noise[6], n)
    jawd_m = np.interp(t, grid, efforts.jaw_velocity) + rng.normal(0.0, vel_noise[6], n)
    jaw_tau_m = jaw_delivered + rng.normal(0.0, eff_noise[6], n)
    jaw_tau_sp = jaw_delivered + rng.normal(0.0, eff_noise[6] * 0.3, n)

    frames = kin_mod.frame_chain(kin, q_m)
    tip_rot = kin_mod.tip_rotation(frames)
    jac = kin_mod.body_jacobian(kin, q_m, frames)
    twist = np.einsum("nij,nj->ni", jac, qd_m)
    g_model = dyn_mod.gravity_effort(
        q_m, frames, arm.model_carriage_mass_kg, arm.model_carriage_offset_m, (0.0, 0.0)
    )
    return PsmStream(
        t_s=t,
        host_receive_ns=receive_ns,
        device_time_s=device_time_s,
        measured_position=q_m,
        measured_velocity=qd_m,
        measured_effort=tau_m,
        setpoint_position=_interp(grid, q_sp, t) + offset,
        setpoint_velocity=_interp(grid, qd_sp, t),
        setpoint_effort=tau_sp,
        jaw_measured_position=jaw_m,
        jaw_measured_velocity=jawd_m,
        jaw_measured_effort=jaw_tau_m,
        jaw_setpoint_position=np.interp(t, grid, jaw_sp),
        jaw_setpoint_velocity=np.interp(t, grid, jawd_sp),
        jaw_setpoint_effort=jaw_tau_sp,
        tip_position_m=frames[6][3].copy(),
        tip_orientation_xyzw=matrix_to_quaternion(tip_rot),
        twist_linear_mps=twist[:, :3].copy(),
        twist_angular_radps=twist[:, 3:].copy(),
        wrench_estimate=dyn_mod.wrench_estimate(jac, tau_m, g_model),
        jacobian=jac,
    )
