"""A simulated clip's streams as the JSON message bytes a session file holds (contract 1).

One generator per topic yields each sample's message in stream order: the force sensor's
wrenches, the true contact wrench, and the PSM's joint states, pose, twist, wrench estimate and
Jacobian. The camera's frames are not here: they are rendered and encoded beside the writer.

Each message type is written twice on purpose, as a string template (fast) and as the dict
``json.dumps`` serialises (the reference): the templates write the bytes ``_dumps`` would
(compact JSON, keys in the same order; Python's json module writes a float as
``float.__repr__`` and an int as ``int.__repr__``), about 4× faster than building a dict per
message and walking it. A stream with a non-finite value (JSON's NaN/Infinity spelling) or a
value of another type takes the dicts; tests compare the two byte for byte.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import Any

import numpy as np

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


def _list(values: list[float]) -> str:
    return "[" + ",".join(map(repr, values)) + "]"


def _encoded(
    columns: Sequence[np.ndarray],
    template: Callable[..., str],
    fields: Callable[..., dict[str, object]],
    *,
    numbered: bool = False,
    fast: bool = True,
) -> Iterator[bytes]:
    """One stream's messages, a row of ``columns`` each (as Python values: a 2-D column gives
    a list per row), with the row's number from 1 appended when ``numbered``:
    ``template(*row)`` when ``fast`` and every column is in the templates' domain, else
    ``_dumps(fields(*row))``. A generator, so building a stream's messages costs nothing."""
    values: list[Iterable[Any]] = [c.tolist() for c in columns]
    if numbered:
        values.append(range(1, len(columns[0]) + 1))
    rows = zip(*values, strict=True)
    if fast and _fast_ok(*columns):
        for row in rows:
            yield template(*row).encode()
    else:
        for row in rows:
            yield _dumps(fields(*row))


def _force_json(t_dev: float, seq: int, force: list[float], torque: list[float], status: int,
                k: int) -> str:  # fmt: skip
    return (
        f'{{"frame_id":"sensor","device_time_s":{t_dev!r},"force_n":{_list(force)},'
        f'"torque_nm":{_list(torque)},"rdt_sequence":{k},"ft_sequence":{seq},'
        f'"status":{status}}}'
    )


def _force_fields(t_dev: float, seq: int, force: list[float], torque: list[float], status: int,
                  k: int) -> dict[str, object]:  # fmt: skip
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
    cols = (f.device_time_s, f.ft_sequence, f.force_n, f.torque_nm, f.status)
    ints = f.ft_sequence.dtype.kind in "iu" and f.status.dtype.kind in "iu"
    return _encoded(cols, _force_json, _force_fields, numbered=True, fast=ints)


def _contact_json(force: list[float], torque: list[float]) -> str:
    return (
        f'{{"frame_id":"sensor","device_time_s":null,"force_n":{_list(force)},'
        f'"torque_nm":{_list(torque)}}}'
    )


def _contact_fields(force: list[float], torque: list[float]) -> dict[str, object]:
    return {"frame_id": "sensor", "device_time_s": None, "force_n": force, "torque_nm": torque}


def contact_messages(clip: SimulatedClip) -> Iterator[bytes]:
    """``/simulation/contact_wrench``: the true contact wrench, with no device time."""
    c = clip.contact
    cols = (c.force_n, c.torque_nm)
    return _encoded(cols, _contact_json, _contact_fields)


def _joint_messages(
    t_dev: np.ndarray, names: Sequence[str], pos: np.ndarray, vel: np.ndarray, eff: np.ndarray
) -> Iterator[bytes]:
    if pos.ndim == 1:
        pos, vel, eff = pos[:, None], vel[:, None], eff[:, None]
    name_list = list(names)
    name_json = json.dumps(name_list, separators=(",", ":"))

    def template(t: float, p: list[float], v: list[float], e: list[float]) -> str:
        return (
            f'{{"device_time_s":{t!r},"name":{name_json},"position":{_list(p)},'
            f'"velocity":{_list(v)},"effort":{_list(e)},"valid":true}}'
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


def _pose_json(td: float, pos: list[float], quat: list[float]) -> str:
    return (
        f'{{"device_time_s":{td!r},"position_m":{_list(pos)},'
        f'"orientation_xyzw":{_list(quat)},"reference_frame":"PSM2_base",'
        f'"moving_frame":"PSM2","valid":true}}'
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


def _twist_json(td: float, lin: list[float], ang: list[float]) -> str:
    return (
        f'{{"device_time_s":{td!r},"linear_mps":{_list(lin)},'
        f'"angular_radps":{_list(ang)},"valid":true}}'
    )


def _twist_fields(td: float, lin: list[float], ang: list[float]) -> dict[str, object]:
    return {"device_time_s": td, "linear_mps": lin, "angular_radps": ang, "valid": True}


def _wrench_json(td: float, w: list[float]) -> str:
    return (
        f'{{"frame_id":"body","device_time_s":{td!r},"force_n":{_list(w[:3])},'
        f'"torque_nm":{_list(w[3:])}}}'
    )


def _wrench_fields(td: float, w: list[float]) -> dict[str, object]:
    return {"frame_id": "body", "device_time_s": td, "force_n": w[:3], "torque_nm": w[3:]}


def _jacobian_json(td: float, j: list[float]) -> str:
    return f'{{"device_time_s":{td!r},"rows":6,"cols":6,"data":{_list(j)},"valid":true}}'


def _jacobian_fields(td: float, j: list[float]) -> dict[str, object]:
    return {"device_time_s": td, "rows": 6, "cols": 6, "data": j, "valid": True}


def psm_messages(clip: SimulatedClip) -> dict[str, Iterator[bytes]]:
    """The PSM's topics, each with its messages (all stamped at the PSM's samples)."""
    p = clip.psm
    t = p.device_time_s
    arm, jaw = topics.PSM_JOINT_NAMES, topics.JAW_JOINT_NAMES
    pose = (t, p.tip_position_m, p.tip_orientation_xyzw)
    twist = (t, p.twist_linear_mps, p.twist_angular_radps)
    wrench = (t, p.wrench_estimate)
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
        topics.PSM_MEASURED_CP: _encoded(pose, _pose_json, _pose_fields),
        topics.PSM_MEASURED_CV: _encoded(twist, _twist_json, _twist_fields),
        topics.PSM_MEASURED_CF: _encoded(wrench, _wrench_json, _wrench_fields),
        topics.PSM_JACOBIAN: _encoded(jacobian, _jacobian_json, _jacobian_fields),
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
