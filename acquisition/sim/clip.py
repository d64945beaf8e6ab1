"""The data of one simulated clip: every stream the rig's devices would deliver, plus truth.

This module is the contract between the simulated rig (which fills it) and its users: the
session writer behind ``acq simulate``, the device fakes (which play it back in real time over
the real protocols) and the tests of curation (which compare against its truth).

Time: ``t_s`` arrays are *true host time* in seconds since the session start (the simulation's
truth); ``host_receive_ns`` is the host UNIX time (ns) at which the recorder would receive the
sample (true time + delivery delay ≥ 0); ``device_time_s`` is the sample's time on the device's
own clock (see ``schemas.session.ClockTruth``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from schemas.conditions import ClipName, Configuration, Material, Tool
from schemas.session import RigGeometry, SimulationTruth

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]
U8 = npt.NDArray[np.uint8]


@dataclass(frozen=True)
class SceneState:
    """What the camera sees at one instant, in the stage frame (m, rad).

    The contract between the physics and the renderer.
    """

    time_s: float
    configuration: Configuration
    material: Material
    tool: Tool
    tip_position_m: F64
    """(3,) tool tip (jaw centre), stage frame."""
    tip_rotation: F64
    """(3, 3) tool-tip frame axes as columns, stage frame; column 2 points along the jaws."""
    rcm_position_m: F64
    """(3,) the remote centre of motion; the shaft runs from the wrist through it."""
    jaw_angle_rad: float
    contact_point_m: F64
    """(2,) x, y on the undeformed tissue surface under the tip (meaningful when in contact)."""
    indentation_m: float
    """Depth δ ≥ 0 the tip presses the surface in (0 when not touching)."""
    grasped: bool
    """Whether the jaws hold the tissue (a pull)."""
    grasp_anchor_m: F64
    """(2,) where the grasped point was when the jaws closed, stage frame x, y."""
    grasp_displacement_m: F64
    """(2,) how far the grasped point has been dragged from its anchor, stage frame x, y."""
    normal_force_n: float
    tangential_force_n: F64
    """(2,) tangential force the tool applies to the tissue, stage frame x, y."""


@dataclass(frozen=True)
class ForceStream:
    """The force sensor's samples (nominally 1 kHz), sensor frame."""

    t_s: F64
    host_receive_ns: I64
    device_time_s: F64
    ft_sequence: I64
    """The sensor's internal sample counter."""
    force_n: F64
    """(n, 3) measured force: contact force + noise + drifting bias."""
    torque_nm: F64
    """(n, 3) measured torque about the sensor origin."""
    status: I64


@dataclass(frozen=True)
class PsmStream:
    """The PSM's state as the dVRK reports it (nominally 200 Hz).

    Joint order: outer_yaw, outer_pitch, outer_insertion, outer_roll, wrist_pitch, wrist_yaw
    (rad, except insertion in m; efforts N·m, insertion N). Jaw arrays are separate (rad, N·m).
    Cartesian quantities are in the PSM base frame (pose) or the tool-tip body frame (twist,
    wrench estimate, Jacobian), as the dVRK's CRTK commands give them.
    """

    t_s: F64
    host_receive_ns: I64
    device_time_s: F64
    measured_position: F64  # (n, 6)
    measured_velocity: F64  # (n, 6)
    measured_effort: F64  # (n, 6)
    setpoint_position: F64  # (n, 6)
    setpoint_velocity: F64  # (n, 6)
    setpoint_effort: F64  # (n, 6)
    jaw_measured_position: F64  # (n,)
    jaw_measured_velocity: F64  # (n,)
    jaw_measured_effort: F64  # (n,)
    jaw_setpoint_position: F64  # (n,)
    jaw_setpoint_velocity: F64  # (n,)
    jaw_setpoint_effort: F64  # (n,)
    tip_position_m: F64  # (n, 3), PSM base frame
    tip_orientation_xyzw: F64  # (n, 4), PSM base frame
    twist_linear_mps: F64  # (n, 3), body frame
    twist_angular_radps: F64  # (n, 3), body frame
    wrench_estimate: F64  # (n, 6), body frame: force N then torque N·m, pinv(Jᵀ)·(τ − g_model)
    jacobian: F64  # (n, 6, 6), body Jacobian, linear rows first


@dataclass(frozen=True)
class CameraStream:
    """The camera's frames (nominally 30 Hz): timing only; pixels come from ``render``."""

    t_s: F64
    """True host time of each frame's exposure (mid-exposure)."""
    host_receive_ns: I64
    device_time_s: F64
    frame_index: I64


@dataclass(frozen=True)
class ContactTruth:
    """The true contact wrench on the physics grid (1 kHz), sensor frame, true host time."""

    t_s: F64
    force_n: F64  # (n, 3)
    torque_nm: F64  # (n, 3)


@dataclass(frozen=True)
class SimulatedClip:
    """Everything one simulated clip produces. Build it with ``acquisition.sim.simulate_clip``."""

    clip: ClipName
    truth: SimulationTruth
    geometry: RigGeometry
    contact: ContactTruth
    force: ForceStream
    psm: PsmStream
    camera: CameraStream
    scene: Callable[[int], SceneState]
    """The scene at camera frame ``i`` (0-based index into ``camera``)."""
    render: Callable[[int], U8]
    """Render camera frame ``i``: (height, width, 3) uint8, BGR (OpenCV order)."""
