"""Forward kinematics, body Jacobian and position inverse kinematics of the PSM with its tool.

One model for the simulated arm (``acquisition.sim``) and the dVRK driver, which computes the
body Jacobian from ``measured_js`` because the streamer cannot send it (``docs/protocols.md``,
"dVRK PSM"); it depends on nothing of the simulation.

The arm is the dVRK PSM in Craig's *modified* Denavit-Hartenberg convention, with the numbers
of ``docs/psm.md`` (from the dVRK's ``psm.json`` and the two tool files). Link ``i``
contributes ``Rx(alpha_i) · Tx(a_i) · Rz(theta_i) · Tz(d_i)``; a revolute joint adds its value to
``theta``, the prismatic insertion adds its value to ``d``, and each joint's ``offset`` is added
to the joint value first. The base frame's origin is the remote centre of motion (RCM): joints
1-3 have no link lengths, so the shaft always passes through it.

Joint vector (6): outer_yaw, outer_pitch, outer_insertion (m), outer_roll, wrist_pitch,
wrist_yaw (rad). The tool-tip frame is the last DH frame times the tool-tip offset (a pure
rotation to the vendor's convention: its z axis points along the jaws). Everything here works
on whole arrays of joint vectors, ``(n, 6)``.

The body Jacobian follows the dVRK (cisst) convention: ``[v; ω] = J_b · q̇`` with ``v`` the
tip's linear velocity and ``ω`` its angular velocity, both expressed in the tool-tip frame;
linear rows first.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from acquisition.errors import AcquisitionError
from schemas.conditions import Tool

F64 = npt.NDArray[np.float64]


class KinematicsError(AcquisitionError, ValueError):
    """Joint values of the wrong shape, or a pose the arm cannot reach within its limits."""


_HALF_PI = 0.5 * np.pi

#: Frames as returned by ``frame_chain``: per frame (x axis, y axis, z axis, origin), each (n, 3).
Chain = list[tuple[F64, F64, F64, F64]]

#: Distance (m) from the RCM to where insertion is zero (joint 3's offset, sign included).
INSERTION_OFFSET_M = -0.4318
#: Shaft length (m) from the insertion frame to the wrist pitch axis (joint 4's d).
SHAFT_D_M = 0.4162


@dataclass(frozen=True)
class ToolKinematics:
    """The modified-DH table of the arm with one tool (joints 1-6), plus joint limits.

    ``alpha``, ``a``, ``d``, ``offset`` are per joint; ``prismatic`` marks the insertion.
    """

    tool: Tool
    alpha: tuple[float, ...]
    a: tuple[float, ...]
    d: tuple[float, ...]
    offset: tuple[float, ...]
    prismatic: tuple[bool, ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    max_effort: tuple[float, ...]
    """Joint effort limits (N·m; N for insertion), from the dVRK's configuration."""
    jaw_max_effort: float
    coupling: tuple[tuple[float, ...], ...]
    """Actuator-to-joint coupling of roll, wrist pitch, wrist yaw, jaw (joint = C · actuator)."""

    @property
    def wrist_length_m(self) -> float:
        """Pitch-to-yaw axis distance (m): joint 6's ``a``, the tool's wrist length."""
        return self.a[5]


_TIP_OFFSET = np.array(
    [[0.0, -1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [-1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
)

_COUPLING_T1 = (
    (-1.5632, 0.0, 0.0, 0.0),
    (0.0, 1.0186, 0.0, 0.0),
    (0.0, -0.8306, 0.6089, 0.6089),
    (0.0, 0.0, -1.2177, 1.2177),
)
_COUPLING_T2 = (
    (-1.563233, 0.0, 0.0, 0.0),
    (0.0, 1.000000, 0.0, 0.0),
    (0.0, -0.630273, 0.457982, 0.457982),
    (0.0, 0.0, -0.915964, 0.915964),
)


def tool_kinematics(tool: Tool) -> ToolKinematics:
    """The PSM's DH table and limits with tool T1 (Cadiere) or T2 (Maryland bipolar)."""
    wrist_a = {Tool.T1: 0.0091, Tool.T2: 0.0107}[tool]
    roll = {Tool.T1: 4.538, Tool.T2: 4.451}[tool]
    pitch = {Tool.T1: 1.396, Tool.T2: 1.222}[tool]
    yaw = {Tool.T1: 1.396, Tool.T2: 1.571}[tool]
    return ToolKinematics(
        tool=tool,
        alpha=(_HALF_PI, -_HALF_PI, _HALF_PI, 0.0, -_HALF_PI, -_HALF_PI),
        a=(0.0, 0.0, 0.0, 0.0, 0.0, wrist_a),
        d=(0.0, 0.0, 0.0, SHAFT_D_M, 0.0, 0.0),
        offset=(_HALF_PI, -_HALF_PI, INSERTION_OFFSET_M, 0.0, -_HALF_PI, -_HALF_PI),
        prismatic=(False, False, True, False, False, False),
        lower=(-4.712, -0.925, 0.0, -roll, -pitch, -yaw),
        upper=(4.712, 0.925, 0.24, roll, pitch, yaw),
        max_effort=(4.97, 4.97, 14.81, 0.33, 0.25, 0.20),
        jaw_max_effort={Tool.T1: 0.16, Tool.T2: 0.19}[tool],
        coupling={Tool.T1: _COUPLING_T1, Tool.T2: _COUPLING_T2}[tool],
    )


def _as_joints(q: F64) -> F64:
    arr = np.asarray(q, dtype=np.float64)
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 6:
        raise KinematicsError(f"joint array: expected shape (n, 6), got {np.shape(q)}")
    return arr


def frame_chain(kin: ToolKinematics, q: F64) -> Chain:
    """Frames 1..6 and the tip as (x axis, y axis, z axis, origin), each (n, 3), base frame.

    Kept as separate contiguous column arrays: far faster than batched 4x4 products.
    """
    qq = _as_joints(q)
    n = qq.shape[0]
    cx = np.zeros((n, 3))
    cy = np.zeros((n, 3))
    cz = np.zeros((n, 3))
    cx[:, 0] = 1.0
    cy[:, 1] = 1.0
    cz[:, 2] = 1.0
    pos = np.zeros((n, 3))
    out: Chain = []
    for i in range(6):
        value = qq[:, i] + kin.offset[i]
        ca, sa = float(np.cos(kin.alpha[i])), float(np.sin(kin.alpha[i]))
        # Rx(alpha) Tx(a) Rz(theta) Tz(d): B = R·Rx(alpha); R' = B·Rz(theta);
        # p' = p + a·R[:, 0] + d·B[:, 2].
        by = ca * cy + sa * cz
        bz = ca * cz - sa * cy
        if kin.a[i] != 0.0:
            pos = pos + kin.a[i] * cx
        if kin.prismatic[i]:
            pos = pos + (kin.d[i] + value)[:, None] * bz
            cy = by
        else:
            if kin.d[i] != 0.0:
                pos = pos + kin.d[i] * bz
            ct = np.cos(value)[:, None]
            st = np.sin(value)[:, None]
            cx, cy = ct * cx + st * by, ct * by - st * cx
        cz = bz
        out.append((cx, cy, cz, pos))
    # Tool-tip offset: a pure rotation; its columns are signed permutations of R's.
    cols = (cx, cy, cz)
    tip_cols = []
    for j in range(3):
        k = int(np.flatnonzero(_TIP_OFFSET[:3, j])[0])
        tip_cols.append(_TIP_OFFSET[k, j] * cols[k])
    out.append((tip_cols[0], tip_cols[1], tip_cols[2], pos))
    return out


def forward(kin: ToolKinematics, q: F64) -> F64:
    """Tool-tip poses in the PSM base frame: ``(n, 4, 4)``."""
    chain = frame_chain(kin, q)
    n = chain[6][3].shape[0]
    out = np.zeros((n, 4, 4))
    out[:, :3, :3] = tip_rotation(chain)
    out[:, :3, 3] = chain[6][3]
    out[:, 3, 3] = 1.0
    return out


def body_jacobian(kin: ToolKinematics, q: F64, chain: Chain | None = None) -> F64:
    """The body Jacobian ``(n, 6, 6)``: tip twist in the tool-tip frame, linear rows first.

    ``chain`` (from ``frame_chain`` at the same ``q``) saves recomputing the frames.
    """
    fr = frame_chain(kin, q) if chain is None else chain
    tx, ty, tz, p_tip = fr[6]
    n = p_tip.shape[0]
    body = np.zeros((n, 6, 6))
    for i in range(6):
        z, origin = fr[i][2], fr[i][3]
        if kin.prismatic[i]:
            lin = z
        else:
            lin = np.cross(z, p_tip - origin)
            for r, axis in enumerate((tx, ty, tz)):
                body[:, 3 + r, i] = np.einsum("ij,ij->i", axis, z)
        for r, axis in enumerate((tx, ty, tz)):
            body[:, r, i] = np.einsum("ij,ij->i", axis, lin)
    return body


def _tip_columns() -> tuple[tuple[int, float], ...]:
    """Per tool-tip axis, which axis of the last DH frame it is and its sign (the offset is a
    signed permutation)."""
    cols = []
    for j in range(3):
        k = int(np.flatnonzero(_TIP_OFFSET[:3, j])[0])
        cols.append((k, float(_TIP_OFFSET[k, j])))
    return tuple(cols)


_TIP_COLUMNS = _tip_columns()


def body_jacobian_one(kin: ToolKinematics, q: Sequence[float]) -> list[float]:
    """The body Jacobian at one joint vector (6 values), row-major (36 floats), as
    ``body_jacobian`` gives it, computed with scalar floats.

    For the dVRK driver, which gets a few joint states at a time: numpy's per-call overhead
    makes ``body_jacobian`` cost about the same for 1 or 4 states (some 80 array operations),
    several times this. Raises ``KinematicsError`` unless ``q`` has 6 values.
    """
    if len(q) != 6:
        raise KinematicsError(f"joint vector: expected 6 values, got {len(q)}")
    cos, sin = math.cos, math.sin
    # Axes x, y, z of the current frame and its origin, in the base frame.
    xx, xy, xz = 1.0, 0.0, 0.0
    yx, yy, yz = 0.0, 1.0, 0.0
    zx, zy, zz = 0.0, 0.0, 1.0
    px, py, pz = 0.0, 0.0, 0.0
    axes: list[tuple[float, float, float, float, float, float]] = []  # z axis, origin
    for i in range(6):
        value = q[i] + kin.offset[i]
        alpha = kin.alpha[i]
        ca, sa = cos(alpha), sin(alpha)
        # As frame_chain: B = R·Rx(alpha); R' = B·Rz(theta); p' = p + a·R[:, 0] + d·B[:, 2].
        bx, by_, bz_ = ca * yx + sa * zx, ca * yy + sa * zy, ca * yz + sa * zz
        nx, ny, nz = ca * zx - sa * yx, ca * zy - sa * yy, ca * zz - sa * yz
        a = kin.a[i]
        if a != 0.0:
            px, py, pz = px + a * xx, py + a * xy, pz + a * xz
        if kin.prismatic[i]:
            d = kin.d[i] + value
            px, py, pz = px + d * nx, py + d * ny, pz + d * nz
            yx, yy, yz = bx, by_, bz_
        else:
            d = kin.d[i]
            if d != 0.0:
                px, py, pz = px + d * nx, py + d * ny, pz + d * nz
            ct, st = cos(value), sin(value)
            xx, xy, xz, yx, yy, yz = (
                ct * xx + st * bx,
                ct * xy + st * by_,
                ct * xz + st * bz_,
                ct * bx - st * xx,
                ct * by_ - st * xy,
                ct * bz_ - st * xz,
            )
        zx, zy, zz = nx, ny, nz
        axes.append((zx, zy, zz, px, py, pz))
    last = ((xx, xy, xz), (yx, yy, yz), (zx, zy, zz))
    tip = [(s * last[k][0], s * last[k][1], s * last[k][2]) for k, s in _TIP_COLUMNS]
    (t0x, t0y, t0z), (t1x, t1y, t1z), (t2x, t2y, t2z) = tip
    out = [0.0] * 36
    for i, (ax, ay, az, ox, oy, oz) in enumerate(axes):
        if kin.prismatic[i]:
            lx, ly, lz = ax, ay, az
        else:
            rx, ry, rz = px - ox, py - oy, pz - oz
            lx, ly, lz = ay * rz - az * ry, az * rx - ax * rz, ax * ry - ay * rx
            out[18 + i] = t0x * ax + t0y * ay + t0z * az
            out[24 + i] = t1x * ax + t1y * ay + t1z * az
            out[30 + i] = t2x * ax + t2y * ay + t2z * az
        out[i] = t0x * lx + t0y * ly + t0z * lz
        out[6 + i] = t1x * lx + t1y * ly + t1z * lz
        out[12 + i] = t2x * lx + t2y * ly + t2z * lz
    return out


def tip_rotation(chain: Chain) -> F64:
    """Tool-tip rotations ``(n, 3, 3)`` (axes as columns, base frame) from a frame chain."""
    tx, ty, tz, _ = chain[6]
    return np.stack([tx, ty, tz], axis=2)


def inverse_position(
    kin: ToolKinematics,
    tip_m: F64,
    wrist: F64,
    iterations: int = 12,
) -> F64:
    """Joints 1-3 that put the tool tip at ``tip_m`` (n, 3, base frame) for given wrist joints.

    ``wrist`` is (n, 3): roll, wrist pitch, wrist yaw (rad), held as given. Solved by Newton
    steps on the tip position, vectorised over all samples, from a straight-wrist guess
    (a spherical-coordinate solution about the RCM). Returns the full joint array (n, 6).
    Raises ``KinematicsError`` if a target is unreachable or the solution leaves the joint limits.
    """
    target = np.asarray(tip_m, dtype=np.float64)
    n = target.shape[0]
    q = np.zeros((n, 6))
    q[:, 3:] = wrist
    # With a straight wrist the tip lies on the shaft at insertion + offset + shaft + wrist.
    reach = np.linalg.norm(target, axis=1)
    u = target / reach[:, None]
    q[:, 2] = reach - (INSERTION_OFFSET_M + SHAFT_D_M + kin.wrist_length_m)
    q[:, 0], q[:, 1] = _shaft_angles(u)
    for _ in range(iterations):
        chain = frame_chain(kin, q)
        p_tip = chain[6][3]
        err = target - p_tip
        cols = []
        for i in range(3):
            z, origin = chain[i][2], chain[i][3]
            cols.append(z if kin.prismatic[i] else np.cross(z, p_tip - origin))
        jac = np.stack(cols, axis=2)
        q[:, :3] += np.linalg.solve(jac, err[:, :, None])[:, :, 0]
        if float(np.max(np.abs(err))) < 1e-10:
            break
    residual = np.linalg.norm(target - frame_chain(kin, q)[6][3], axis=1)
    worst = float(residual.max()) if n else 0.0
    if worst > 1e-7:
        raise KinematicsError(f"inverse kinematics ({kin.tool}): residual {worst:.2e} m")
    low = np.asarray(kin.lower[:3])
    high = np.asarray(kin.upper[:3])
    if np.any(q[:, :3] < low) or np.any(q[:, :3] > high):
        raise KinematicsError(f"inverse kinematics ({kin.tool}): target outside joint limits")
    return q


def _shaft_angles(u: F64) -> tuple[F64, F64]:
    """Outer yaw and pitch that point the insertion axis along unit vectors ``u`` (n, 3).

    With this table the insertion axis is ``(sin q1 cos q2, -sin q2, -cos q1 cos q2)``.
    """
    q2 = -np.arcsin(np.clip(u[:, 1], -1.0, 1.0))
    q1 = np.arctan2(u[:, 0], -u[:, 2])
    return q1, q2
