"""Rotation matrices and unit quaternions (x, y, z, w): the one conversion each way.

The session file stores orientations as quaternions in ROS order (x, y, z, w) with w ≥ 0;
the dVRK streamer sends 3×3 matrices; the physics baseline turns quaternions back into
matrices to rotate body-frame wrenches. Acquisition and the estimators both use these (and
neither may import the other), so they live beside the contracts.

Both functions take a batch (``(n, 3, 3)`` or ``(n, 4)``); a single rotation is a batch of
one. Matrix to quaternion uses Shepperd's method: it divides by the largest of 4w², 4x², 4y²,
4z², which keeps it exact for every rotation, half-turns included.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]


def matrix_to_quaternion(rotation: npt.ArrayLike) -> F64:
    """Unit quaternions ``(n, 4)`` (x, y, z, w; w ≥ 0) of rotation matrices ``(n, 3, 3)``."""
    r = np.asarray(rotation, dtype=np.float64)
    if r.ndim != 3 or r.shape[1:] != (3, 3):
        raise ValueError(f"rotation matrices: expected shape (n, 3, 3), got {r.shape}")
    diag = np.stack([r[:, 0, 0], r[:, 1, 1], r[:, 2, 2]], axis=1)
    trace = diag.sum(axis=1)
    # 4w², 4x², 4y², 4z² (each up to the same factor); divide by the root of the largest.
    squares = np.stack(
        [
            1.0 + trace,
            1.0 + 2.0 * diag[:, 0] - trace,
            1.0 + 2.0 * diag[:, 1] - trace,
            1.0 + 2.0 * diag[:, 2] - trace,
        ],
        axis=1,
    )
    best = np.argmax(squares, axis=1)
    s = 2.0 * np.sqrt(np.maximum(squares[np.arange(len(r)), best], 1e-300))
    wx, wy, wz = r[:, 2, 1] - r[:, 1, 2], r[:, 0, 2] - r[:, 2, 0], r[:, 1, 0] - r[:, 0, 1]
    xy, xz, yz = r[:, 0, 1] + r[:, 1, 0], r[:, 0, 2] + r[:, 2, 0], r[:, 1, 2] + r[:, 2, 1]
    q = s / 4.0
    # (x, y, z, w) for each choice of the largest component: w, x, y, z.
    candidates = np.stack(
        [
            np.stack([wx / s, wy / s, wz / s, q], axis=1),
            np.stack([q, xy / s, xz / s, wx / s], axis=1),
            np.stack([xy / s, q, yz / s, wy / s], axis=1),
            np.stack([xz / s, yz / s, q, wz / s], axis=1),
        ],
        axis=1,
    )
    quat: F64 = candidates[np.arange(len(r)), best]
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    quat *= np.where(quat[:, 3:4] < 0.0, -1.0, 1.0)
    return quat


def quaternion_to_matrix(quat_xyzw: npt.ArrayLike) -> F64:
    """Rotation matrices ``(n, 3, 3)`` of quaternions ``(n, 4)`` (x, y, z, w; normalised first)."""
    q = np.asarray(quat_xyzw, dtype=np.float64)
    if q.ndim != 2 or q.shape[1] != 4:
        raise ValueError(f"quaternions: expected shape (n, 4), got {q.shape}")
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    x, y, z, w = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=1,
    )


def matrix_to_quaternion_one(rotation: Sequence[Sequence[float]]) -> list[float]:
    """One rotation matrix (row-major nested sequences) as ``[x, y, z, w]``, w ≥ 0.

    The same conversion as :func:`matrix_to_quaternion` for a single matrix, in plain Python:
    the dVRK reader converts one pose per datagram (200 Hz), where this takes about 1 µs and
    the batch form's NumPy set-up about 50 µs. A test holds the two to 1e-15 of each other.
    """
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = rotation
    trace = m00 + m11 + m22
    squares = (
        1.0 + trace,
        1.0 + 2.0 * m00 - trace,
        1.0 + 2.0 * m11 - trace,
        1.0 + 2.0 * m22 - trace,
    )
    best = max(range(4), key=squares.__getitem__)
    s = 2.0 * math.sqrt(max(squares[best], 1e-300))
    q = s / 4.0
    wx, wy, wz = (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s
    xy, xz, yz = (m01 + m10) / s, (m02 + m20) / s, (m12 + m21) / s
    x, y, z, w = ((wx, wy, wz, q), (q, xy, xz, wx), (xy, q, yz, wy), (xz, yz, q, wz))[best]
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    sign = -1.0 if w < 0.0 else 1.0
    return [sign * x / norm, sign * y / norm, sign * z / norm, sign * w / norm]


def determinant_one(m: Sequence[Sequence[float]]) -> float:
    """The determinant of one 3×3 matrix (row-major nested sequences), in plain Python."""
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = m
    return (
        m00 * (m11 * m22 - m12 * m21)
        - m01 * (m10 * m22 - m12 * m20)
        + m02 * (m10 * m21 - m11 * m20)
    )


def transposed_times_one(
    rotation: Sequence[Sequence[float]], x: float, y: float, z: float
) -> list[float]:
    """``Rᵀ · (x, y, z)`` for one row-major 3×3 ``rotation``, in plain Python (one small
    product a datagram, where numpy's set-up costs more than the arithmetic)."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = rotation
    return [
        r00 * x + r10 * y + r20 * z,
        r01 * x + r11 * y + r21 * z,
        r02 * x + r12 * y + r22 * z,
    ]
