"""``acq export rosbag2``: a session file as a ROS 2 bag with CRTK names and standard messages.

The session is read in a stream (log-time order) and each message becomes the standard ROS
message of its stream; the device clock goes in ``header.stamp`` (0 where the session has
none), the host receive time is the bag's timestamp, and the session info rides along in the
bag's ``custom_data`` so that importing the bag gives the same session back.

The same writer makes bags in the study's layout (ROS 1, dVRK 1.7 names, base-oriented
``twist_body_current``, force stamped 0), which is how the tests and the benchmark build
study-style bags from simulated sessions.
"""

from __future__ import annotations

import json
import math
import shutil
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from rosbags.rosbag1 import Writer as Ros1Writer
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Ros2Writer
from rosbags.typesys import Stores, get_typestore

from acquisition.importers import conversion as cv
from acquisition.importers.errors import BagImportError
from acquisition.importers.session_io import SessionReader
from schemas import topics as tp
from sessions.errors import SessionExistsError

Layout = Literal["crtk", "study"]
Storage = Literal["mcap", "sqlite3", "ros1"]

#: dVRK 1.7's joint names (``state_joint_*``), in the contract's order.
DVRK17_JOINT_NAMES = (
    "outer_yaw",
    "outer_pitch",
    "outer_insertion",
    "outer_roll",
    "outer_wrist_pitch",
    "outer_wrist_yaw",
)

#: Bag topic per session topic, per layout (``{arm}`` is the arm's name).
LAYOUTS: dict[str, dict[str, str]] = {
    "crtk": {
        tp.FORCE: "/force_torque_sensor_broadcaster/wrench",
        tp.PSM_MEASURED_JS: "/{arm}/measured_js",
        tp.PSM_SETPOINT_JS: "/{arm}/setpoint_js",
        tp.JAW_MEASURED_JS: "/{arm}/jaw/measured_js",
        tp.JAW_SETPOINT_JS: "/{arm}/jaw/setpoint_js",
        tp.PSM_MEASURED_CP: "/{arm}/measured_cp",
        tp.PSM_MEASURED_CV: "/{arm}/local/measured_cv",
        tp.PSM_MEASURED_CF: "/{arm}/body/measured_cf",
        tp.PSM_JACOBIAN: "/{arm}/body/jacobian",
        tp.CAMERA_IMAGE: "/camera/left/image_color/compressed",
        tp.CAMERA_RIGHT_IMAGE: "/camera/right/image_color/compressed",
    },
    "study": {
        tp.FORCE: "/force_sensor",
        tp.PSM_MEASURED_JS: "/dvrk/{arm}/state_joint_current",
        tp.PSM_SETPOINT_JS: "/dvrk/{arm}/state_joint_desired",
        tp.JAW_MEASURED_JS: "/dvrk/{arm}/state_jaw_current",
        tp.JAW_SETPOINT_JS: "/dvrk/{arm}/state_jaw_desired",
        tp.PSM_MEASURED_CP: "/dvrk/{arm}/position_cartesian_current",
        tp.PSM_MEASURED_CV: "/dvrk/{arm}/twist_body_current",
        tp.PSM_MEASURED_CF: "/dvrk/{arm}/wrench_body_current",
        tp.PSM_JACOBIAN: "/dvrk/{arm}/jacobian_body",
        tp.CAMERA_IMAGE: "/camera/left/image_color/compressed",
        tp.CAMERA_RIGHT_IMAGE: "camera/right/image_color/compressed",  # as the study wrote it
    },
}

_TYPES: dict[str, str] = {
    tp.FORCE: "geometry_msgs/msg/WrenchStamped",
    tp.PSM_MEASURED_JS: "sensor_msgs/msg/JointState",
    tp.PSM_SETPOINT_JS: "sensor_msgs/msg/JointState",
    tp.JAW_MEASURED_JS: "sensor_msgs/msg/JointState",
    tp.JAW_SETPOINT_JS: "sensor_msgs/msg/JointState",
    tp.PSM_MEASURED_CP: "geometry_msgs/msg/PoseStamped",
    tp.PSM_MEASURED_CV: "geometry_msgs/msg/TwistStamped",
    tp.PSM_MEASURED_CF: "geometry_msgs/msg/WrenchStamped",
    tp.PSM_JACOBIAN: "std_msgs/msg/Float64MultiArray",
    tp.CAMERA_IMAGE: "sensor_msgs/msg/CompressedImage",
    tp.CAMERA_RIGHT_IMAGE: "sensor_msgs/msg/CompressedImage",
}
_PSM_TOPICS = frozenset(t for t in _TYPES if t.startswith("/PSM/"))
_INFO_OF_IMAGE = {
    tp.CAMERA_IMAGE: tp.CAMERA_FRAME_INFO,
    tp.CAMERA_RIGHT_IMAGE: tp.CAMERA_RIGHT_FRAME_INFO,
}
_IMAGE_OF_INFO = {v: k for k, v in _INFO_OF_IMAGE.items()}


@dataclass(frozen=True)
class BagLayout:
    """How to write a bag: names, storage, and the study's quirks where asked."""

    layout: Layout = "crtk"
    storage: Storage = "mcap"
    arm: str = "PSM1"
    psm_every: int = 1
    """Keep every n-th sample of each PSM stream (2 turns a 200 Hz session into 100 Hz)."""
    zero_stamps: frozenset[str] = frozenset()
    """Session topics whose ``header.stamp`` is written as 0 (the study's force publisher)."""
    jacobian: bool = True
    custom_session: bool = True
    chunk_bytes: int = 1 << 20
    """ROS 1 only: uncompressed chunk size (``rosbag record``'s default is 768 KiB)."""


STUDY_LAYOUT = BagLayout(
    layout="study",
    storage="ros1",
    arm="PSM2",
    zero_stamps=frozenset({tp.FORCE}),
    custom_session=False,
)
"""The study's bags: ROS 1, dVRK 1.7 names, arm PSM2, the force publisher's zero stamps, and
nothing of forcekit's own (a bag as the study's rig recorded it)."""


class MessageFactory:
    """Builds the standard ROS messages of one generation (ROS 1 or ROS 2) and serialises them."""

    def __init__(self, ros1: bool) -> None:
        self.ros1 = ros1
        self.store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
        t = self.store.types
        self._time = t["builtin_interfaces/msg/Time"]
        self._header = t["std_msgs/msg/Header"]
        self._vec = t["geometry_msgs/msg/Vector3"]
        self._point = t["geometry_msgs/msg/Point"]
        self._quat = t["geometry_msgs/msg/Quaternion"]
        self.types = t

    def serialize(self, msg: Any, msgtype: str) -> bytes:
        """The wire bytes of ``msg``."""
        if self.ros1:
            return bytes(self.store.serialize_ros1(msg, msgtype))
        return bytes(self.store.serialize_cdr(msg, msgtype))

    def header(self, stamp_s: float | None, frame_id: str = "") -> Any:
        """A header stamped ``stamp_s`` (0 when ``None``)."""
        if stamp_s is None or not math.isfinite(stamp_s) or stamp_s <= 0:
            sec, nsec = 0, 0
        else:
            total = round(stamp_s * 1e9)
            sec, nsec = divmod(total, 1_000_000_000)
        stamp = self._time(sec=int(sec), nanosec=int(nsec))
        if self.ros1:
            return self._header(seq=0, stamp=stamp, frame_id=frame_id)
        return self._header(stamp=stamp, frame_id=frame_id)

    def vec(self, v: Any) -> Any:
        return self._vec(x=float(v[0]), y=float(v[1]), z=float(v[2]))

    def wrench(self, stamp_s: float | None, force: Any, torque: Any, frame_id: str = "") -> Any:
        W = self.types["geometry_msgs/msg/Wrench"]
        return self.types["geometry_msgs/msg/WrenchStamped"](
            header=self.header(stamp_s, frame_id),
            wrench=W(force=self.vec(force), torque=self.vec(torque)),
        )

    def joints(self, stamp_s: float | None, names: Any, pos: Any, vel: Any, eff: Any) -> Any:
        f64 = np.float64
        return self.types["sensor_msgs/msg/JointState"](
            header=self.header(stamp_s),
            name=list(names),
            position=np.asarray(pos, dtype=f64),
            velocity=np.asarray(vel, dtype=f64),
            effort=np.asarray(eff, dtype=f64),
        )

    def pose(self, stamp_s: float | None, pos: Any, quat: Any, frame_id: str = "") -> Any:
        P = self.types["geometry_msgs/msg/Pose"]
        p = self._point(x=float(pos[0]), y=float(pos[1]), z=float(pos[2]))
        q = self._quat(x=float(quat[0]), y=float(quat[1]), z=float(quat[2]), w=float(quat[3]))
        return self.types["geometry_msgs/msg/PoseStamped"](
            header=self.header(stamp_s, frame_id), pose=P(position=p, orientation=q)
        )

    def twist(self, stamp_s: float | None, lin: Any, ang: Any) -> Any:
        T = self.types["geometry_msgs/msg/Twist"]
        return self.types["geometry_msgs/msg/TwistStamped"](
            header=self.header(stamp_s), twist=T(linear=self.vec(lin), angular=self.vec(ang))
        )

    def matrix(self, data: Any, rows: int, cols: int) -> Any:
        dim = self.types["std_msgs/msg/MultiArrayDimension"]
        layout = self.types["std_msgs/msg/MultiArrayLayout"](
            dim=[
                dim(label="rows", size=rows, stride=rows * cols),
                dim(label="cols", size=cols, stride=cols),
            ],
            data_offset=0,
        )
        return self.types["std_msgs/msg/Float64MultiArray"](
            layout=layout, data=np.asarray(data, dtype=np.float64)
        )

    def image(self, stamp_s: float | None, data: bytes, fmt: str, frame_id: str = "") -> Any:
        return self.types["sensor_msgs/msg/CompressedImage"](
            header=self.header(stamp_s, frame_id),
            format=fmt,
            data=np.frombuffer(data, dtype=np.uint8),
        )


class BagSink:
    """A ROS 1 bag or a ROS 2 bag folder being written; topics registered on first use."""

    def __init__(self, path: Path, storage: Storage, chunk_bytes: int = 1 << 20) -> None:
        self.path = path
        self.ros1 = storage == "ros1"
        self.factory = MessageFactory(self.ros1)
        if self.ros1:
            self._w: Any = Ros1Writer(path)
            self._w.chunk_threshold = chunk_bytes
        else:
            plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
            self._w = Ros2Writer(path, version=8, storage_plugin=plugin)
        self._w.open()
        self._conns: dict[str, Any] = {}

    def write(self, topic: str, msgtype: str, msg: Any, t_ns: int) -> None:
        """Serialise and write ``msg`` on ``topic`` at receive time ``t_ns``."""
        conn = self._conns.get(topic)
        if conn is None:
            conn = self._w.add_connection(topic, msgtype, typestore=self.factory.store)
            self._conns[topic] = conn
        self._w.write(conn, t_ns, self.factory.serialize(msg, msgtype))

    def set_custom_data(self, key: str, value: str) -> None:
        """ROS 2 only: a ``custom_data`` entry of ``metadata.yaml``."""
        if not self.ros1:
            self._w.set_custom_data(key, value)

    def close(self) -> None:
        self._w.close()


def _session_messages(reader: SessionReader) -> Iterator[tuple[str, int, int, bytes]]:
    for raw in reader.iter_raw():
        yield raw.topic, raw.log_time_ns, raw.sequence, raw.data


def export_session(session: Path, out: Path, layout: BagLayout | None = None) -> Path:
    """Write ``session`` as a bag at ``out`` (a ROS 1 file or a ROS 2 folder); returns ``out``.

    Refuses an existing ``out``; on error removes what it wrote.
    """
    layout = layout or BagLayout()
    if out.exists():
        raise SessionExistsError(f"{out}: already there; not overwriting")
    names = {k: v.format(arm=layout.arm) for k, v in LAYOUTS[layout.layout].items()}
    out.parent.mkdir(parents=True, exist_ok=True)
    sink = BagSink(out, layout.storage, layout.chunk_bytes)
    try:
        with SessionReader(session) as reader:
            if layout.custom_session:
                sink.set_custom_data("forcekit.session", reader.info.model_dump_json())
            _write_all(reader, sink, names, layout)
        sink.close()
    except BaseException:
        try:
            sink.close()
        finally:
            if out.is_dir():
                shutil.rmtree(out, ignore_errors=True)
            else:
                out.unlink(missing_ok=True)
        raise
    return out


def _write_all(
    reader: SessionReader, sink: BagSink, names: dict[str, str], layout: BagLayout
) -> None:
    _Exporter(sink, names, layout).run(reader)


class _Exporter:
    """Writes one session's messages into a bag: images paired with their frame info, the
    twist rotated into the base frame for the study's layout (by the pose nearest in time),
    the PSM streams decimated to the layout's rate."""

    def __init__(self, sink: BagSink, names: dict[str, str], layout: BagLayout) -> None:
        self.sink = sink
        self.f = sink.factory
        self.names = names
        self.layout = layout
        self.counts: dict[str, int] = {}
        self.poses: deque[tuple[float, Any]] = deque(maxlen=16)
        self.pending: deque[tuple[float, int, Any]] = deque()
        self.frames: dict[tuple[str, int, int], tuple[str, Any]] = {}
        self.base_twist = layout.layout == "study"
        arm_names = DVRK17_JOINT_NAMES if layout.layout == "study" else tp.PSM_JOINT_NAMES
        self.joint_names = {
            tp.PSM_MEASURED_JS: arm_names,
            tp.PSM_SETPOINT_JS: arm_names,
            tp.JAW_MEASURED_JS: tp.JAW_JOINT_NAMES,
            tp.JAW_SETPOINT_JS: tp.JAW_JOINT_NAMES,
        }

    def stamp(self, topic: str, value: Any) -> float | None:
        return None if topic in self.layout.zero_stamps or value is None else float(value)

    def put(self, topic: str, msg: Any, t_ns: int) -> None:
        self.sink.write(self.names[topic], _TYPES[topic], msg, t_ns)

    def flush_twists(self, up_to: float, force: bool = False) -> None:
        pending, poses = self.pending, self.poses
        while pending and (force or pending[0][0] <= up_to or len(pending) > 32):
            instant, t_ns, m = pending.popleft()
            rot = min(poses, key=lambda p: abs(p[0] - instant))[1] if poses else np.eye(3)
            lin = rot @ np.asarray(m["linear_mps"])
            ang = rot @ np.asarray(m["angular_radps"])
            stamp = self.stamp(tp.PSM_MEASURED_CV, m["device_time_s"])
            self.put(tp.PSM_MEASURED_CV, self.f.twist(stamp, lin, ang), t_ns)

    def run(self, reader: SessionReader) -> None:
        for topic, t_ns, seq, data in _session_messages(reader):
            if self._skipped(topic):
                continue
            if topic in _INFO_OF_IMAGE or topic in _IMAGE_OF_INFO:
                self.frame(topic, t_ns, seq, data)
            else:
                self.message(topic, t_ns, json.loads(data))
        self.flush_twists(math.inf, force=True)
        if self.counts.get(tp.PSM_MEASURED_JS, 0) == 0:
            raise BagImportError(f"{reader.path}: no {tp.PSM_MEASURED_JS} messages to export")

    def _skipped(self, topic: str) -> bool:
        if topic not in _TYPES and topic not in _IMAGE_OF_INFO:
            return True
        if topic == tp.PSM_JACOBIAN and not self.layout.jacobian:
            return True
        if topic in _PSM_TOPICS:
            n = self.counts.get(topic, 0)
            self.counts[topic] = n + 1
            return n % self.layout.psm_every != 0
        return False

    def frame(self, topic: str, t_ns: int, seq: int, data: bytes) -> None:
        """One half of a camera frame (image or frame info); written once both are in."""
        image_topic = _IMAGE_OF_INFO.get(topic, topic)
        key = (image_topic, t_ns, seq)
        kind = "info" if topic in _IMAGE_OF_INFO else "image"
        other = self.frames.pop(key, None)
        if other is None:
            self.frames[key] = (kind, data)
            return
        info_b, image_b = (data, other[1]) if kind == "info" else (other[1], data)
        info = json.loads(info_b)
        img = CompressedImage.FromString(image_b)
        frame_id = "camera_left" if image_topic == tp.CAMERA_IMAGE else "camera_right"
        stamp = self.stamp(image_topic, info.get("device_time_s"))
        self.put(image_topic, self.f.image(stamp, bytes(img.data), str(img.format), frame_id), t_ns)

    def message(self, topic: str, t_ns: int, m: dict[str, Any]) -> None:
        f, st = self.f, self.stamp(topic, m.get("device_time_s"))
        if topic in (tp.FORCE, tp.PSM_MEASURED_CF):
            frame = "sensor" if topic == tp.FORCE else "body"
            self.put(topic, f.wrench(st, m["force_n"], m["torque_nm"], frame), t_ns)
        elif topic in self.joint_names:
            joints = f.joints(
                st, self.joint_names[topic], m["position"], m["velocity"], m["effort"]
            )
            self.put(topic, joints, t_ns)
        elif topic == tp.PSM_MEASURED_CP:
            pose = f.pose(st, m["position_m"], m["orientation_xyzw"], m.get("reference_frame", ""))
            self.put(topic, pose, t_ns)
            instant = st if st is not None else t_ns * 1e-9
            self.poses.append((instant, cv.quat_to_matrix(m["orientation_xyzw"])))
            self.flush_twists(instant)
        elif topic == tp.PSM_MEASURED_CV:
            if self.base_twist:
                self.pending.append((st if st is not None else t_ns * 1e-9, t_ns, m))
                self.flush_twists(self.poses[-1][0] if self.poses else -math.inf)
            else:
                self.put(topic, f.twist(st, m["linear_mps"], m["angular_radps"]), t_ns)
        elif topic == tp.PSM_JACOBIAN:
            matrix = f.matrix(m["data"], int(m.get("rows", 6)), int(m.get("cols", 6)))
            self.put(topic, matrix, t_ns)


def export_sessions(sessions: list[Path], out_dir: Path, *, arm: str = "PSM1") -> list[Path]:
    """``acq export rosbag2``: each session as ``out_dir/CLIP`` (a ROS 2 MCAP bag folder)."""
    outs = []
    for s in sessions:
        outs.append(
            export_session(s, out_dir / s.stem, BagLayout(layout="crtk", storage="mcap", arm=arm))
        )
    return outs
