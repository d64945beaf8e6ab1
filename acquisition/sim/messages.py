"""A simulated clip's streams as the JSON message bytes a session file holds (contract 1).

One iterator per topic yields each sample's message in stream order: the force sensor's
wrenches, the true contact wrench, and the PSM's joint states, pose, twist, wrench estimate and
Jacobian. The camera's frames are not here: they are rendered and encoded beside the writer.

Each message type is written twice on purpose, as a bytes template (fast) and as the dict
``json.dumps`` serialises (the reference). The fast path serialises a block of each column of a
stream in one call of orjson straight from the numpy array (a float in about 45 ns, its shortest
round-trip spelling), splits the text into rows, and fills one template per message: about 6×
faster than formatting each message in Python. Its numbers parse to the very floats and ints
the dicts hold (it spells ``1e-7`` where Python writes ``1e-07``); a stream with a non-finite
value (JSON's NaN/Infinity spelling) or a value of another type takes the dicts. Tests compare
the two message for message.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator, Sequence

import numpy as np
import orjson

from acquisition.sim.clip import SimulatedClip
from schemas import topics


def _dumps(obj: object) -> bytes:
    return json.dumps(obj, separators=(",", ":")).encode()


def _fast_ok(*arrays: np.ndarray) -> bool:
    """Whether every array is finite float or int data (the templates' domain)."""
    for a in arrays:
        if a.dtype.kind == "f":
            if not bool(np.isfinite(a).all()):
                return False
        elif a.dtype.kind not in "iu":
            return False
    return True


def _rows(column: np.ndarray) -> list[bytes]:
    """Each row of ``column`` as JSON text: its number for a (n,) column, its numbers joined
    by commas (the inside of a JSON array) for (n, k, ...)."""
    n = column.shape[0]
    if n == 0:
        return []
    flat = column.reshape(n, -1) if column.ndim > 1 else column
    if flat.ndim == 2 and flat.shape[1] == 0:
        return [b""] * n
    text = orjson.dumps(np.ascontiguousarray(flat), option=orjson.OPT_SERIALIZE_NUMPY)
    rows = text[2:-2].split(b"],[") if flat.ndim == 2 else text[1:-1].split(b",")
    if len(rows) != n:  # pragma: no cover - numbers never hold the separators
        raise ValueError(f"JSON of a {column.shape} column split into {len(rows)} rows")
    return rows


#: Rows serialised per call: enough that a call's overhead is nothing, few enough that the
#: writer starts at once and the text of a long clip is never all in memory.
BLOCK_ROWS = 4096


def _encoded(
    columns: Sequence[np.ndarray],
    template: bytes,
    fields: Callable[..., dict[str, object]],
    *,
    fast: bool = True,
) -> Iterator[bytes]:
    """One stream's messages, a row of ``columns`` each: ``template % row`` (each column's row
    as JSON text; a 2-D column's goes inside the template's brackets) when ``fast`` and every
    column is in the templates' domain, else ``_dumps(fields(*row))`` with the row as Python
    values (a 2-D column gives a list). Lazy: ``BLOCK_ROWS`` rows at a time."""
    if fast and _fast_ok(*columns):
        return _templated(columns, template)
    values = [c.tolist() for c in columns]
    return (_dumps(fields(*row)) for row in zip(*values, strict=True))


def _templated(columns: Sequence[np.ndarray], template: bytes) -> Iterator[bytes]:
    count = len(columns[0])
    for start in range(0, count, BLOCK_ROWS):
        texts = [_rows(c[start : start + BLOCK_ROWS]) for c in columns]
        yield from [template % row for row in zip(*texts, strict=True)]


#: The templates: ``%s`` per column, in column order; a 2-D column's inside brackets.
_FORCE_JSON = (
    b'{"frame_id":"sensor","device_time_s":%s,"force_n":[%s],"torque_nm":[%s],'
    b'"rdt_sequence":%s,"ft_sequence":%s,"status":%s}'
)


def _force_fields(t_dev: float, force: list[float], torque: list[float], k: int, seq: int,
                  status: int) -> dict[str, object]:  # fmt: skip
    return {
        "frame_id": "sensor",
        "device_time_s": t_dev,
        "force_n": force,
        "torque_nm": torque,
        "rdt_sequence": k,
        "ft_sequence": seq,
        "status": status,
    }


def force_messages(clip: SimulatedClip) -> Iterator[bytes]:
    """``/force_sensor/wrench``: one message per RDT record (``rdt_sequence`` from 1)."""
    f = clip.force
    n = len(f.device_time_s)
    rdt = np.arange(1, n + 1, dtype=np.int64)
    cols = (f.device_time_s, f.force_n, f.torque_nm, rdt, f.ft_sequence, f.status)
    ints = f.ft_sequence.dtype.kind in "iu" and f.status.dtype.kind in "iu"
    return _encoded(cols, _FORCE_JSON, _force_fields, fast=ints)


_CONTACT_JSON = b'{"frame_id":"sensor","device_time_s":null,"force_n":[%s],"torque_nm":[%s]}'


def _contact_fields(force: list[float], torque: list[float]) -> dict[str, object]:
    return {"frame_id": "sensor", "device_time_s": None, "force_n": force, "torque_nm": torque}


def contact_messages(clip: SimulatedClip) -> Iterator[bytes]:
    """``/simulation/contact_wrench``: the true contact wrench, with no device time."""
    c = clip.contact
    cols = (c.force_n, c.torque_nm)
    return _encoded(cols, _CONTACT_JSON, _contact_fields)


def _joint_messages(
    t_dev: np.ndarray, names: Sequence[str], pos: np.ndarray, vel: np.ndarray, eff: np.ndarray
) -> Iterator[bytes]:
    if pos.ndim == 1:
        pos, vel, eff = pos[:, None], vel[:, None], eff[:, None]
    name_list = list(names)
    name_json = json.dumps(name_list, separators=(",", ":")).replace("%", "%%").encode()
    template = (
        b'{"device_time_s":%s,"name":' + name_json + b',"position":[%s],"velocity":[%s],'
        b'"effort":[%s],"valid":true}'
    )

    def fields(t: float, p: list[float], v: list[float], e: list[float]) -> dict[str, object]:
        return {
            "device_time_s": t,
            "name": name_list,
            "position": p,
            "velocity": v,
            "effort": e,
            "valid": True,
        }

    cols = (t_dev, pos, vel, eff)
    return _encoded(cols, template, fields)


_POSE_JSON = (
    b'{"device_time_s":%s,"position_m":[%s],"orientation_xyzw":[%s],'
    b'"reference_frame":"PSM2_base","moving_frame":"PSM2","valid":true}'
)


def _pose_fields(td: float, pos: list[float], quat: list[float]) -> dict[str, object]:
    return {
        "device_time_s": td,
        "position_m": pos,
        "orientation_xyzw": quat,
        "reference_frame": "PSM2_base",
        "moving_frame": "PSM2",
        "valid": True,
    }


_TWIST_JSON = b'{"device_time_s":%s,"linear_mps":[%s],"angular_radps":[%s],"valid":true}'


def _twist_fields(td: float, lin: list[float], ang: list[float]) -> dict[str, object]:
    return {"device_time_s": td, "linear_mps": lin, "angular_radps": ang, "valid": True}


_WRENCH_JSON = b'{"frame_id":"body","device_time_s":%s,"force_n":[%s],"torque_nm":[%s]}'


def _wrench_fields(td: float, f: list[float], tq: list[float]) -> dict[str, object]:
    return {"frame_id": "body", "device_time_s": td, "force_n": f, "torque_nm": tq}


_JACOBIAN_JSON = b'{"device_time_s":%s,"rows":6,"cols":6,"data":[%s],"valid":true}'


def _jacobian_fields(td: float, j: list[float]) -> dict[str, object]:
    return {"device_time_s": td, "rows": 6, "cols": 6, "data": j, "valid": True}


def psm_messages(clip: SimulatedClip) -> dict[str, Iterator[bytes]]:
    """The PSM's topics, each with its messages (all stamped at the PSM's samples)."""
    p = clip.psm
    t = p.device_time_s
    arm, jaw = topics.PSM_JOINT_NAMES, topics.JAW_JOINT_NAMES
    pose = (t, p.tip_position_m, p.tip_orientation_xyzw)
    twist = (t, p.twist_linear_mps, p.twist_angular_radps)
    wrench = (t, p.wrench_estimate[:, :3], p.wrench_estimate[:, 3:])
    jacobian = (t, p.jacobian.reshape(len(t), 36))
    return {
        topics.PSM_MEASURED_JS: _joint_messages(
            t, arm, p.measured_position, p.measured_velocity, p.measured_effort
        ),
        topics.PSM_SETPOINT_JS: _joint_messages(
            t, arm, p.setpoint_position, p.setpoint_velocity, p.setpoint_effort
        ),
        topics.JAW_MEASURED_JS: _joint_messages(
            t, jaw, p.jaw_measured_position, p.jaw_measured_velocity, p.jaw_measured_effort
        ),
        topics.JAW_SETPOINT_JS: _joint_messages(
            t, jaw, p.jaw_setpoint_position, p.jaw_setpoint_velocity, p.jaw_setpoint_effort
        ),
        topics.PSM_MEASURED_CP: _encoded(pose, _POSE_JSON, _pose_fields),
        topics.PSM_MEASURED_CV: _encoded(twist, _TWIST_JSON, _twist_fields),
        topics.PSM_MEASURED_CF: _encoded(wrench, _WRENCH_JSON, _wrench_fields),
        topics.PSM_JACOBIAN: _encoded(jacobian, _JACOBIAN_JSON, _jacobian_fields),
    }


def frame_info_message(clip: SimulatedClip, i: int, encoding: str) -> bytes:
    """The frame info (``topics.CAMERA_FRAME_INFO``) of the clip's ``i``-th frame, sent as
    ``encoding``."""
    cam = clip.camera
    return _dumps(
        {
            "frame_index": int(cam.frame_index[i]),
            "device_time_s": float(cam.device_time_s[i]),
            "width": clip.geometry.image_width,
            "height": clip.geometry.image_height,
            "encoding": encoding,
            "dropped_before": 0,
        }
    )
