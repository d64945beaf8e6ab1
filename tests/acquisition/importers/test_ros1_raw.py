"""ROS 1 messages decoded from their bytes give what ``rosbags`` deserialises, an indexed bag's
messages come in ``rosbags``' order, and a message that does not decode is a one-line error."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.rosbag1 import Writer as Ros1Writer
from rosbags.typesys import Stores, get_typestore

from acquisition.importers import conversion as cv
from acquisition.importers import ros1_raw, ros2_raw
from acquisition.importers.bags import BagSource
from acquisition.importers.conversion import FROM_MESSAGE
from acquisition.importers.errors import WrongTypeError
from acquisition.importers.profiles import IMAGE, JOINTS, MATRIX, POSE, TWIST, WRENCH

STORE = get_typestore(Stores.ROS1_NOETIC)
T = STORE.types


def _header(stamp: tuple[int, int], frame: str) -> Any:
    return T["std_msgs/msg/Header"](
        seq=7,
        stamp=T["builtin_interfaces/msg/Time"](sec=stamp[0], nanosec=stamp[1]),
        frame_id=frame,
    )


def _vec(x: float, y: float, z: float) -> Any:
    return T["geometry_msgs/msg/Vector3"](x=x, y=y, z=z)


def _messages(frame: str, stamp: tuple[int, int]) -> list[tuple[str, Any]]:
    """One message of each type, with this frame_id (its length moves every field after it)."""
    h = _header(stamp, frame)
    g = "geometry_msgs/msg/"
    dims = [T["std_msgs/msg/MultiArrayDimension"](label=lab, size=6, stride=s) for lab, s in
            (("rows", 36), ("cólumns", 6))]  # fmt: skip
    return [
        (WRENCH, T[g + "WrenchStamped"](header=h, wrench=T[g + "Wrench"](
            force=_vec(1.5, -2, 3e-300), torque=_vec(0, -0.0, 1e9)))),
        (TWIST, T[g + "TwistStamped"](
            header=h, twist=T[g + "Twist"](linear=_vec(0.1, 0.2, 0.3), angular=_vec(-1, 2, -3)))),
        (POSE, T[g + "PoseStamped"](header=h, pose=T[g + "Pose"](
            position=T[g + "Point"](x=0.01, y=0.02, z=-0.1),
            orientation=T[g + "Quaternion"](x=0.1, y=0.2, z=0.3, w=0.9)))),
        (JOINTS, T["sensor_msgs/msg/JointState"](
            header=h, name=["outer_yaw", "ñame", ""], position=np.array([0.1, 0.2, 0.3]),
            velocity=np.array([1.0, 2.0]), effort=np.array([], dtype=np.float64))),
        (MATRIX, T["std_msgs/msg/Float64MultiArray"](
            layout=T["std_msgs/msg/MultiArrayLayout"](dim=dims, data_offset=3),
            data=np.arange(36, dtype=np.float64) / 7)),
        (IMAGE, T["sensor_msgs/msg/CompressedImage"](
            header=h, format="jpeg", data=np.frombuffer(b"\xff\xd8" + bytes(range(256)) * 3,
                                                        dtype=np.uint8))),
    ]  # fmt: skip


def _plain(value: Any) -> Any:
    """Values made comparable: sequences as lists, byte buffers as bytes."""
    if isinstance(value, memoryview | np.ndarray) and getattr(value, "dtype", np.uint8) == np.uint8:
        return bytes(value)
    if isinstance(value, tuple | list | np.ndarray):
        return [_plain(v) for v in value]
    return value


@pytest.mark.parametrize(
    ("frame", "stamp"), [("", (0, 0)), ("base", (1_700_000_000, 999_999_999)), ("é" * 13, (5, 0))]
)
def test_each_type_decodes_as_rosbags_deserialises_it(frame: str, stamp: tuple[int, int]) -> None:
    for msgtype, msg in _messages(frame, stamp):
        raw = bytes(STORE.serialize_ros1(msg, msgtype))
        ours = ros1_raw.DECODERS[msgtype](memoryview(raw))
        theirs = FROM_MESSAGE[msgtype](STORE.deserialize_ros1(raw, msgtype))
        assert _plain(ours) == _plain(theirs), msgtype


@pytest.mark.parametrize(
    ("frame", "stamp"), [("", (0, 0)), ("bas", (1_700_000_000, 999_999_999)), ("é" * 13, (5, 0))]
)
def test_each_type_decodes_from_cdr_as_rosbags_deserialises_it(
    frame: str, stamp: tuple[int, int]
) -> None:
    store = get_typestore(Stores.ROS2_HUMBLE)
    for msgtype, msg in _messages(frame, stamp):
        raw = bytes(store.serialize_cdr(msg, msgtype))
        assert ros2_raw.little_endian(raw)
        ours = ros2_raw.DECODERS[msgtype](memoryview(raw))
        theirs = FROM_MESSAGE[msgtype](store.deserialize_cdr(raw, msgtype))
        assert _plain(ours) == _plain(theirs), msgtype


def test_md5_table_is_the_standard_definitions() -> None:
    for msgtype, md5 in ros1_raw.MD5.items():
        assert STORE.generate_msgdef(msgtype)[1] == md5


def _bag(path: Path, chunk_bytes: int = 600, compression: str | None = None) -> Path:
    """Two topics (and a second connection on one of them), equal receive times across
    connections, times going back across chunks."""
    writer = Ros1Writer(path)
    writer.chunk_threshold = chunk_bytes
    if compression is not None:
        writer.set_compression(Ros1Writer.CompressionFormat[compression])
    msgs = dict(_messages("f", (3, 4)))
    with writer as w:
        a = w.add_connection("/a", WRENCH, typestore=STORE)
        b = w.add_connection("/b", POSE, typestore=STORE)
        a2 = w.add_connection("/a", WRENCH, typestore=STORE, callerid="other")
        times = [5, 5, 3, 9, 1, 5, 5, 2, 8, 8]
        for i, t in enumerate(times):
            for conn, msgtype in ((a, WRENCH), (b, POSE), (a2, WRENCH)):
                if (i + conn.id) % 3:
                    w.write(conn, t * 1000 + i % 2, STORE.serialize_ros1(msgs[msgtype], msgtype))
    return path


@pytest.mark.parametrize("compression", [None, "LZ4", "BZ2"])
def test_indexed_messages_come_in_rosbags_order(tmp_path: Path, compression: str | None) -> None:
    bag = _bag(tmp_path / "order.bag", compression=compression)
    with AnyReader([bag]) as r:
        conns = [c for c in r.connections if c.topic != "/b"] + [
            c for c in r.connections if c.topic == "/b"
        ]
        theirs = [(c.id, t, bytes(raw)) for c, t, raw in r.messages(connections=conns)]
        ours = [
            (conns[rank].id, t, bytes(raw))
            for rank, t, raw in ros1_raw.indexed_messages(r.readers[0], conns)
        ]
        chunks = len(r.readers[0].chunks)  # type: ignore[union-attr]
    assert chunks > 3 and len(ours) == 20
    assert len({t for _c, t, _d in ours}) < 15  # ties across connections
    assert ours == theirs


def test_bag_source_gives_each_topics_values(tmp_path: Path) -> None:
    bag = _bag(tmp_path / "C_M1_T1_1.bag")
    with BagSource(bag) as src:
        got = [(topic, _plain(values)) for topic, _t, values in src.decoded(["/a", "/b"])]
    wrench = [3.000000004, [1.5, -2.0, 3e-300, 0.0, -0.0, 1e9]]
    pose = [3.000000004, [0.01, 0.02, -0.1], [0.1, 0.2, 0.3, 0.9], "f"]
    assert {topic for topic, _v in got} == {"/a", "/b"}
    assert all(v == (wrench if topic == "/a" else pose) for topic, v in got)


def test_a_message_that_does_not_decode_is_a_one_line_error(tmp_path: Path) -> None:
    bag = tmp_path / "C_M1_T1_1.bag"
    msgs = dict(_messages("f", (3, 4)))
    with Ros1Writer(bag) as w:
        c = w.add_connection("/a", WRENCH, typestore=STORE)
        w.write(c, 1000, STORE.serialize_ros1(msgs[WRENCH], WRENCH)[:-9])
    with BagSource(bag) as src, pytest.raises(WrongTypeError) as err:
        list(src.decoded(["/a"]))
    assert "topic /a" in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_a_value_that_is_not_finite_is_refused(bad: float) -> None:
    where = "x.bag: topic /force"
    assert cv.wrench_json(None, (1.0, 2.0, 3.0, 0.0, 0.0, 1e-7), "sensor", where) == (
        b'{"frame_id":"sensor","device_time_s":null,"force_n":[1.0,2.0,3.0],'
        b'"torque_nm":[0.0,0.0,1e-7]}'
    )
    with pytest.raises(WrongTypeError, match=r"x\.bag: topic /force: a value that is not finite"):
        cv.wrench_json(2.5, (1.0, bad, 3.0, 0.0, 0.0, 0.0), "sensor", where)
    with pytest.raises(WrongTypeError, match="not finite"):
        cv.twist_json(None, (1.0, 2.0, 3.0), (0.0, bad, 0.0))
