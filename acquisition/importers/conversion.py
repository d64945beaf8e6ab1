"""ROS messages (their plain values: ``FROM_MESSAGE``, ``ros1_raw``) → contract-1 messages, as
JSON bytes, written from templates (numbers by orjson, in their shortest round-trip form).

The rules (``docs/protocols.md``, "ROS recordings"):
- ``header.stamp`` is the device's clock; a zero stamp means the device gave none, so
  ``device_time_s`` is ``null`` and curation uses the bag's receive time (``log_time``).
- dVRK 1.7 joint names map onto the contract's by order; the jaw is one joint named ``jaw``.
- ``twist_body_current`` / ``measured_cv`` are base-oriented: the body twist is ``Rᵀ ·`` them,
  with ``R`` the rotation of the tool-tip pose at the same instant. ``local/measured_cv`` is
  already the body twist.
- ``Float64MultiArray`` matrices are row-major whatever their layout labels say.
- With no Jacobian topic, the body Jacobian is computed from the measured joints with the tool's
  kinematic model (the same model the dVRK uses).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from typing import Any

import numpy as np
import numpy.typing as npt
import orjson

from acquisition.importers.errors import WrongTypeError
from acquisition.importers.profiles import IMAGE, JOINTS, MATRIX, POSE, TWIST, WRENCH
from acquisition.kinematics import ToolKinematics, body_jacobian, tool_kinematics
from schemas import topics as tp
from schemas.conditions import Tool

F64 = npt.NDArray[np.float64]

JPEG_MAGIC = b"\xff\xd8"
PNG_MAGIC = b"\x89PNG"


def stamp_s(msg: Any) -> float | None:
    """``header.stamp`` in seconds, or ``None`` when it is zero (no device clock)."""
    st = msg.header.stamp
    if st.sec == 0 and st.nanosec == 0:
        return None
    return float(st.sec) + float(st.nanosec) * 1e-9


def _num(value: float | None) -> bytes:
    """A JSON number (``null`` for ``None``); the stamp is a float, always finite."""
    return orjson.dumps(value)


def _vec(v: Any) -> list[float]:
    return [float(v.x), float(v.y), float(v.z)]


def _dumps(obj: dict[str, Any]) -> bytes:
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()


def _array(values: Any, where: str) -> bytes:
    """``values`` (Python floats, or an array) as a JSON array of numbers (orjson: shortest
    round-trip forms, ten times ``repr``'s speed); an error naming ``where`` for NaN or inf
    (which orjson writes as ``null``: no number holds an "l")."""
    if isinstance(values, np.ndarray):
        values = values.tolist()
    out = orjson.dumps(values)
    if b"l" in out:
        raise WrongTypeError(f"{where}: a value that is not finite ({list(values)[:12]})")
    return out


def _finite_dump(obj: dict[str, Any], nulls: int, where: str, values: Any) -> bytes:
    """``obj`` as JSON by orjson, in one call; ``nulls`` is how many ``null`` it holds by
    design (a missing stamp): any more is a NaN or inf among ``values``, which orjson writes
    as ``null`` (the keys and fixed strings around them hold no "null")."""
    out = orjson.dumps(obj)
    if out.count(b"null") != nulls:
        raise WrongTypeError(f"{where}: a value that is not finite ({list(values)[:12]})")
    return out


def wrench_json(
    device_time_s: float | None, values: Any, frame_id: str, where: str = "wrench"
) -> bytes:
    """Force (N) and torque (N·m), six values → ``forcekit.WrenchSample`` (``frame_id``
    'sensor' or 'body')."""
    obj = {
        "frame_id": frame_id,
        "device_time_s": device_time_s,
        "force_n": values[:3],
        "torque_nm": values[3:],
    }
    return _finite_dump(obj, device_time_s is None, where, values)


def _floats(values: Any) -> list[float]:
    if isinstance(values, np.ndarray):
        out: list[float] = values.astype(np.float64, copy=False).ravel().tolist()
        return out
    return [float(x) for x in values]


def joints_json(
    device_time_s: float | None,
    position: Any,
    velocity: Any,
    effort: Any,
    names: tuple[str, ...],
    where: str,
) -> bytes:
    """A joint state → ``forcekit.JointState`` with the contract's names, by order.

    ``names`` are the contract's joint names (six arm joints, or the jaw); a message with fewer
    positions is refused (``where`` names the bag and topic in the error).
    """
    n = len(names)
    if len(position) < n:
        raise WrongTypeError(f"{where}: a joint state with {len(position)} positions; expected {n}")
    p, v, e = position[:n], velocity[:n], effort[:n]
    obj = {"device_time_s": device_time_s, "name": names, "position": p, "velocity": v, "effort": e}
    return _finite_dump(obj, device_time_s is None, where, [*p, *v, *e])


def pose_parts(msg: Any) -> tuple[list[float], list[float]]:
    """A ``PoseStamped`` → (position m, quaternion x y z w), PSM base frame."""
    p, q = msg.pose.position, msg.pose.orientation
    return _vec(p), [float(q.x), float(q.y), float(q.z), float(q.w)]


_FRAME_JSON: dict[str, bytes] = {}


def pose_json(
    device_time_s: float | None,
    position: Any,
    orientation_xyzw: Any,
    reference_frame: str,
    where: str = "pose",
) -> bytes:
    """Position (m) and orientation of the tool tip, PSM base frame → ``forcekit.PoseSample``."""
    frame = _FRAME_JSON.get(reference_frame)
    if frame is None:
        frame = _FRAME_JSON.setdefault(reference_frame, json.dumps(reference_frame).encode())
    return b'{"device_time_s":%b,"position_m":%b,"orientation_xyzw":%b,"reference_frame":%b}' % (
        _num(device_time_s),
        _array(position, where),
        _array(orientation_xyzw, where),
        frame,
    )


def quat_to_matrix(q_xyzw: list[float]) -> F64:
    """Rotation matrix (columns = body axes in the base frame) of a unit quaternion x y z w."""
    x, y, z, w = np.asarray(q_xyzw, dtype=np.float64) / np.linalg.norm(q_xyzw)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


Rotation = tuple[float, float, float, float, float, float, float, float, float]


def quat_rotation(q_xyzw: Any) -> Rotation:
    """``quat_to_matrix`` in plain floats, row by row (no numpy: a few microseconds less a
    pose, which adds up at 100 Hz)."""
    x, y, z, w = q_xyzw
    n = math.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    return (
        1 - 2 * (y * y + z * z),
        2 * (x * y - z * w),
        2 * (x * z + y * w),
        2 * (x * y + z * w),
        1 - 2 * (x * x + z * z),
        2 * (y * z - x * w),
        2 * (x * z - y * w),
        2 * (y * z + x * w),
        1 - 2 * (x * x + y * y),
    )


def rotate_back(r: Rotation, v: Any) -> tuple[float, float, float]:
    """``Rᵀ · v`` for ``r`` as ``quat_rotation`` gives it: a base-frame vector in the body."""
    a, b, c = v
    return (
        r[0] * a + r[3] * b + r[6] * c,
        r[1] * a + r[4] * b + r[7] * c,
        r[2] * a + r[5] * b + r[8] * c,
    )


def twist_parts(msg: Any) -> tuple[F64, F64]:
    """A ``TwistStamped`` → (linear m/s, angular rad/s) as given."""
    t = msg.twist
    return np.array(_vec(t.linear)), np.array(_vec(t.angular))


def twist_json(
    device_time_s: float | None,
    linear: Any,
    angular: Any,
    rotation: Rotation | None = None,
    where: str = "twist",
) -> bytes:
    """``forcekit.TwistSample`` (body frame, m/s and rad/s); ``rotation`` (base ← tip, as
    ``quat_rotation`` gives it) turns a base-oriented twist into the body twist (``Rᵀ · v``,
    ``Rᵀ · ω``)."""
    if rotation is not None:
        linear = rotate_back(rotation, linear)
        angular = rotate_back(rotation, angular)
    return b'{"device_time_s":%b,"linear_mps":%b,"angular_radps":%b}' % (
        _num(device_time_s),
        _array(linear, where),
        _array(angular, where),
    )


def jacobian_json(data: Any, where: str) -> bytes:
    """36 values (row-major, whatever a ``Float64MultiArray``'s layout says) →
    ``forcekit.Jacobian``. The message has no header: no device clock."""
    if len(data) != 36:
        raise WrongTypeError(f"{where}: a Jacobian with {len(data)} values; expected 36 (6x6)")
    return b'{"device_time_s":null,"rows":6,"cols":6,"data":%b}' % _array(data, where)


def computed_jacobian_json(
    kin: ToolKinematics, q6: list[float], device_time_s: float | None
) -> bytes:
    """The body Jacobian at joint positions ``q6`` (6 joints), from the tool's model."""
    jac = body_jacobian(kin, np.asarray(q6, dtype=np.float64)[None, :])[0]
    return _dumps(
        {"device_time_s": device_time_s, "rows": 6, "cols": 6, "data": _floats(jac.ravel())}
    )


def kinematics_for(tool: Tool) -> ToolKinematics:
    """The arm's kinematic model with ``tool``."""
    return tool_kinematics(tool)


def image_format(data: bytes | memoryview, declared: str, where: str) -> str:
    """'jpeg' or 'png' from the bytes' magic (ROS ``format`` strings vary); else an error."""
    head = bytes(data[:4])
    if head.startswith(JPEG_MAGIC):
        return "jpeg"
    if head.startswith(PNG_MAGIC):
        return "png"
    raise WrongTypeError(f"{where}: an image that is neither JPEG nor PNG (format {declared!r})")


def frame_info_json(
    frame_index: int, device_time_s: float | None, size: tuple[int, int], encoding: str
) -> bytes:
    """``forcekit.FrameInfo`` of one imported frame."""
    return _dumps(
        {
            "frame_index": frame_index,
            "device_time_s": device_time_s,
            "width": size[0],
            "height": size[1],
            "encoding": encoding,
        }
    )


#: Contract joint names per joint role.
JOINT_NAMES: dict[str, tuple[str, ...]] = {
    "measured_js": tp.PSM_JOINT_NAMES,
    "setpoint_js": tp.PSM_JOINT_NAMES,
    "jaw_measured_js": tp.JAW_JOINT_NAMES,
    "jaw_setpoint_js": tp.JAW_JOINT_NAMES,
}


def _msg_wrench(msg: Any) -> tuple[float | None, list[float]]:
    f, t = msg.wrench.force, msg.wrench.torque
    return stamp_s(msg), [*_vec(f), *_vec(t)]


def _msg_twist(msg: Any) -> tuple[float | None, list[float], list[float]]:
    t = msg.twist
    return stamp_s(msg), _vec(t.linear), _vec(t.angular)


def _msg_pose(msg: Any) -> tuple[float | None, list[float], list[float], str]:
    pos, quat = pose_parts(msg)
    return stamp_s(msg), pos, quat, str(msg.header.frame_id)


def _msg_joints(msg: Any) -> tuple[float | None, list[float], list[float], list[float]]:
    return stamp_s(msg), _floats(msg.position), _floats(msg.velocity), _floats(msg.effort)


def _msg_matrix(msg: Any) -> list[float]:
    return _floats(msg.data)


def _msg_image(msg: Any) -> tuple[float | None, str, Any]:
    return stamp_s(msg), str(msg.format), msg.data


#: Per message type: a deserialised message (as ``rosbags`` gives it) → the plain values the
#: importer takes, the same as ``ros1_raw.DECODERS`` gives from the serialised bytes.
FROM_MESSAGE: dict[str, Callable[[Any], Any]] = {
    WRENCH: _msg_wrench,
    TWIST: _msg_twist,
    POSE: _msg_pose,
    JOINTS: _msg_joints,
    MATRIX: _msg_matrix,
    IMAGE: _msg_image,
}
