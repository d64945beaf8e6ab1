"""ROS messages (as ``rosbags`` deserialises them) → contract-1 messages, as JSON bytes.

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
from typing import Any

import numpy as np
import numpy.typing as npt

from acquisition.importers.errors import WrongTypeError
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


def _num(value: float | None) -> str:
    """A JSON number (``null`` for ``None``); ``repr`` is the shortest round-trip form, as
    ``json.dumps`` writes it."""
    return "null" if value is None else repr(float(value))


def _nums(values: list[float]) -> str:
    return ",".join([repr(v) for v in values])


def _finite(text: str, where: str) -> str:
    # repr of a finite float never holds an "n"; "nan" and "inf" do.
    if "n" in text:
        raise WrongTypeError(f"{where}: a value that is not a finite number ({text[:80]})")
    return text


def _vec(v: Any) -> list[float]:
    return [float(v.x), float(v.y), float(v.z)]


def _dumps(obj: dict[str, Any]) -> bytes:
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()


def wrench_json(msg: Any, frame_id: str, where: str = "wrench") -> bytes:
    """A ``WrenchStamped`` → ``forcekit.WrenchSample`` (``frame_id`` 'sensor' or 'body')."""
    w = msg.wrench
    f, t = w.force, w.torque
    values = _finite(_nums([f.x, f.y, f.z, t.x, t.y, t.z]), where).split(",")
    return (
        f'{{"frame_id":"{frame_id}","device_time_s":{_num(stamp_s(msg))},'
        f'"force_n":[{",".join(values[:3])}],"torque_nm":[{",".join(values[3:])}]}}'
    ).encode()


def _floats(values: Any) -> list[float]:
    if isinstance(values, np.ndarray):
        out: list[float] = values.astype(np.float64, copy=False).ravel().tolist()
        return out
    return [float(x) for x in values]


_NAMES_JSON: dict[tuple[str, ...], str] = {}


def joints_json(msg: Any, names: tuple[str, ...], where: str) -> bytes:
    """A ``JointState`` → ``forcekit.JointState`` with the contract's names, by order.

    ``names`` are the contract's joint names (six arm joints, or the jaw); a message with fewer
    positions is refused (``where`` names the bag and topic in the error).
    """
    n = len(names)
    pos = _floats(msg.position)
    if len(pos) < n:
        raise WrongTypeError(f"{where}: a joint state with {len(pos)} positions; expected {n}")
    p = _nums(pos[:n])
    v = _nums(_floats(msg.velocity)[:n])
    e = _nums(_floats(msg.effort)[:n])
    _finite(p + v + e, where)
    body = f'"position":[{p}],"velocity":[{v}],"effort":[{e}]'
    names_json = _NAMES_JSON.get(names)
    if names_json is None:
        names_json = _NAMES_JSON.setdefault(names, json.dumps(list(names)))
    return (f'{{"device_time_s":{_num(stamp_s(msg))},"name":{names_json},{body}}}').encode()


def pose_parts(msg: Any) -> tuple[list[float], list[float]]:
    """A ``PoseStamped`` → (position m, quaternion x y z w), PSM base frame."""
    p, q = msg.pose.position, msg.pose.orientation
    return _vec(p), [float(q.x), float(q.y), float(q.z), float(q.w)]


def pose_json(msg: Any) -> bytes:
    """A ``PoseStamped`` → ``forcekit.PoseSample``."""
    pos, quat = pose_parts(msg)
    return _dumps(
        {
            "device_time_s": stamp_s(msg),
            "position_m": pos,
            "orientation_xyzw": quat,
            "reference_frame": str(msg.header.frame_id),
        }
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


def twist_parts(msg: Any) -> tuple[F64, F64]:
    """A ``TwistStamped`` → (linear m/s, angular rad/s) as given."""
    t = msg.twist
    return np.array(_vec(t.linear)), np.array(_vec(t.angular))


def twist_json(
    device_time_s: float | None, linear: F64, angular: F64, rotation: F64 | None = None
) -> bytes:
    """``forcekit.TwistSample`` (body frame); ``rotation`` (base ← tip) turns a base-oriented
    twist into the body twist (``Rᵀ · v``, ``Rᵀ · ω``)."""
    if rotation is not None:
        linear = rotation.T @ linear
        angular = rotation.T @ angular
    return _dumps(
        {
            "device_time_s": device_time_s,
            "linear_mps": [float(v) for v in linear],
            "angular_radps": [float(v) for v in angular],
        }
    )


def jacobian_json(msg: Any, where: str) -> bytes:
    """A ``Float64MultiArray`` of 36 values (row-major, whatever its layout says) →
    ``forcekit.Jacobian``. The message has no header: no device clock."""
    data = _floats(msg.data)
    if len(data) != 36:
        raise WrongTypeError(f"{where}: a Jacobian with {len(data)} values; expected 36 (6x6)")
    return _dumps({"device_time_s": None, "rows": 6, "cols": 6, "data": data})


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


def image_format(data: bytes, declared: str, where: str) -> str:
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
