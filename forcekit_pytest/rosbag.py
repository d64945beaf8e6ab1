"""A small study-style ROS 1 bag (dVRK 1.7 topics and conventions), written with ``rosbags``
from a simulated clip, for tests of importers and of code that reads the study's bags.

It follows the study's layout (``Configuration_Material_Tool_Index.bag``) and the facts an
importer must get right (``docs/protocols.md``, "ROS recordings"):

- ``/force_sensor`` (``WrenchStamped``) leaves ``header.stamp`` at 0: the bag's receive time is
  its only clock; it is published at the simulated sensor's rate, sensor frame.
- the dVRK topics (arm ``PSM2``) at 100 Hz (every second sample of the 200 Hz simulated PSM),
  stamped with the host receive time; joint names are dVRK 1.7's, the jaw its own topic;
- ``twist_body_current`` is ``R · (J_body · q̇)`` (the body twist rotated into the base frame by
  the rotation of ``position_cartesian_current``), ``wrench_body_current`` the body-frame
  estimate; Jacobians are ``Float64MultiArray`` 6×6, row-major; ``jacobian_spatial`` is the body
  Jacobian with both row blocks rotated into the base frame;
- both cameras publish the same JPEG frames (``sensor_msgs/CompressedImage``, 30 Hz).

Deterministic: the same clip gives the same bag, byte for byte.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np
from rosbags.rosbag1 import Writer
from rosbags.typesys import Stores, get_typestore

from acquisition.sim.clip import SimulatedClip
from schemas.rotations import quaternion_to_matrix

#: The arm the bag's dVRK topics are named after.
ARM = "PSM2"
#: dVRK 1.7's joint names (the jaw is its own topic).
JOINT_NAMES = (
    "outer_yaw",
    "outer_pitch",
    "outer_insertion",
    "outer_roll",
    "outer_wrist_pitch",
    "outer_wrist_yaw",
)
#: Topic → ROS message type of every stream in the bag.
TOPICS: dict[str, str] = {
    "/force_sensor": "geometry_msgs/msg/WrenchStamped",
    f"/dvrk/{ARM}/position_cartesian_current": "geometry_msgs/msg/PoseStamped",
    f"/dvrk/{ARM}/position_cartesian_desired": "geometry_msgs/msg/PoseStamped",
    f"/dvrk/{ARM}/state_joint_current": "sensor_msgs/msg/JointState",
    f"/dvrk/{ARM}/state_joint_desired": "sensor_msgs/msg/JointState",
    f"/dvrk/{ARM}/state_jaw_current": "sensor_msgs/msg/JointState",
    f"/dvrk/{ARM}/state_jaw_desired": "sensor_msgs/msg/JointState",
    f"/dvrk/{ARM}/twist_body_current": "geometry_msgs/msg/TwistStamped",
    f"/dvrk/{ARM}/wrench_body_current": "geometry_msgs/msg/WrenchStamped",
    f"/dvrk/{ARM}/jacobian_body": "std_msgs/msg/Float64MultiArray",
    f"/dvrk/{ARM}/jacobian_spatial": "std_msgs/msg/Float64MultiArray",
    "/camera/left/image_color/compressed": "sensor_msgs/msg/CompressedImage",
    "/camera/right/image_color/compressed": "sensor_msgs/msg/CompressedImage",
}
#: Every n-th simulated PSM sample is published (200 Hz → dVRK 1.7's default 100 Hz).
PSM_DECIMATION = 2
#: JPEG quality of the camera frames.
JPEG_QUALITY = 80


def bag_name(clip: SimulatedClip) -> str:
    """The study's file name for ``clip``: ``C_M1_T1_3.bag`` (index not zero-padded)."""
    c = clip.clip
    return f"{c.configuration.value}_{c.material.value}_{c.tool.value}_{c.index}.bag"


def write_study_bag(clip: SimulatedClip, path: Path) -> Path:
    """Write ``clip`` as a study-style ROS 1 bag at ``path`` (which must not exist)."""
    store = get_typestore(Stores.ROS1_NOETIC)
    t = store.types
    messages: list[tuple[int, int, str, Any]] = []  # (receive ns, order, topic, message)
    seq = {topic: 0 for topic in TOPICS}

    def header(stamp_ns: int, frame: str, topic: str) -> Any:
        seq[topic] += 1
        stamp = t["builtin_interfaces/msg/Time"](sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)
        return t["std_msgs/msg/Header"](seq=seq[topic], stamp=stamp, frame_id=frame)

    def vec(v: Any) -> Any:
        return t["geometry_msgs/msg/Vector3"](x=float(v[0]), y=float(v[1]), z=float(v[2]))

    def add(ns: int, topic: str, message: Any) -> None:
        messages.append((int(ns), len(messages), topic, message))

    f = clip.force
    for i in range(len(f.t_s)):
        wrench = t["geometry_msgs/msg/Wrench"](force=vec(f.force_n[i]), torque=vec(f.torque_nm[i]))
        msg = t["geometry_msgs/msg/WrenchStamped"](
            header=header(0, "", "/force_sensor"), wrench=wrench
        )
        add(f.host_receive_ns[i], "/force_sensor", msg)

    p = clip.psm
    arm = f"/dvrk/{ARM}/"
    tip_rotations = quaternion_to_matrix(p.tip_orientation_xyzw)  # base frame ← tip frame
    for i in range(0, len(p.t_s), PSM_DECIMATION):
        ns = int(p.host_receive_ns[i])
        rot = tip_rotations[i]
        pose = t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](*map(float, p.tip_position_m[i])),
            orientation=t["geometry_msgs/msg/Quaternion"](*map(float, p.tip_orientation_xyzw[i])),
        )
        for kind in ("current", "desired"):
            topic = arm + f"position_cartesian_{kind}"
            add(
                ns,
                topic,
                t["geometry_msgs/msg/PoseStamped"](header=header(ns, "", topic), pose=pose),
            )
        joints = (
            ("state_joint_current", JOINT_NAMES, p.measured_position[i], p.measured_velocity[i],
             p.measured_effort[i]),
            ("state_joint_desired", JOINT_NAMES, p.setpoint_position[i], p.setpoint_velocity[i],
             p.setpoint_effort[i]),
            ("state_jaw_current", ("jaw",), [p.jaw_measured_position[i]],
             [p.jaw_measured_velocity[i]], [p.jaw_measured_effort[i]]),
            ("state_jaw_desired", ("jaw",), [p.jaw_setpoint_position[i]],
             [p.jaw_setpoint_velocity[i]], [p.jaw_setpoint_effort[i]]),
        )  # fmt: skip
        for name, names, pos, vel, eff in joints:
            topic = arm + name
            add(
                ns,
                topic,
                t["sensor_msgs/msg/JointState"](
                    header=header(ns, "", topic),
                    name=list(names),
                    position=np.asarray(pos, np.float64),
                    velocity=np.asarray(vel, np.float64),
                    effort=np.asarray(eff, np.float64),
                ),
            )
        twist = t["geometry_msgs/msg/Twist"](
            linear=vec(rot @ p.twist_linear_mps[i]), angular=vec(rot @ p.twist_angular_radps[i])
        )
        topic = arm + "twist_body_current"
        add(
            ns,
            topic,
            t["geometry_msgs/msg/TwistStamped"](header=header(ns, "", topic), twist=twist),
        )
        w = p.wrench_estimate[i]
        topic = arm + "wrench_body_current"
        add(
            ns,
            topic,
            t["geometry_msgs/msg/WrenchStamped"](
                header=header(ns, "", topic),
                wrench=t["geometry_msgs/msg/Wrench"](force=vec(w[:3]), torque=vec(w[3:])),
            ),
        )
        body = np.asarray(p.jacobian[i], np.float64)
        spatial = np.vstack([rot @ body[:3], rot @ body[3:]])
        for name, matrix in (("jacobian_body", body), ("jacobian_spatial", spatial)):
            add(ns, arm + name, _matrix(t, matrix))

    cam = clip.camera
    for i in range(len(cam.t_s)):
        ns = int(cam.host_receive_ns[i])
        ok, buf = cv2.imencode(".jpg", clip.render(i), [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
        if not ok:  # pragma: no cover
            raise RuntimeError(f"{path}: JPEG encoding of frame {i} failed")
        for side in ("left", "right"):
            topic = f"/camera/{side}/image_color/compressed"
            add(
                ns,
                topic,
                t["sensor_msgs/msg/CompressedImage"](
                    header=header(ns, f"camera_{side}", topic),
                    format="jpeg",
                    data=np.frombuffer(bytes(buf), np.uint8),
                ),
            )

    messages.sort(key=lambda m: (m[0], m[1]))
    path.parent.mkdir(parents=True, exist_ok=True)
    with Writer(path) as writer:
        connections = {
            topic: writer.add_connection(topic, msgtype, typestore=store)
            for topic, msgtype in TOPICS.items()
        }
        for ns, _, topic, message in messages:
            data = store.serialize_ros1(message, TOPICS[topic])
            writer.write(connections[topic], ns, data)
    return path


def _matrix(t: Any, matrix: np.ndarray[Any, Any]) -> Any:
    """A 6×6 ``Float64MultiArray``, row-major (rows are the outer dimension)."""
    dim = t["std_msgs/msg/MultiArrayDimension"]
    layout = t["std_msgs/msg/MultiArrayLayout"](
        dim=[dim(label="rows", size=6, stride=36), dim(label="cols", size=6, stride=6)],
        data_offset=0,
    )
    return t["std_msgs/msg/Float64MultiArray"](
        layout=layout, data=np.ascontiguousarray(matrix, np.float64).ravel()
    )
