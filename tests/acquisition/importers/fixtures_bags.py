"""Small bags made with ``rosbags`` writers from the simulated fixture sessions, and helpers to
compare sessions stream by stream."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Ros2Writer
from rosbags.typesys import Stores, get_typestore

from acquisition.importers.export import STUDY_LAYOUT, export_session
from sessions.arrays import SessionArrays
from sessions.reader import SessionReader

FIXTURES = Path(__file__).resolve().parents[2] / "fixtures" / "sessions"
#: JPEG-encoded simulated clips (3 s at 160×90), with their simulation truth.
CLIP_A = FIXTURES / "C_M1_T1_02.mcap"
CLIP_B = FIXTURES / "C_M1_T1_03.mcap"


def study_bag(session: Path, out: Path, **changes: object) -> Path:
    """A study-layout ROS 1 bag of ``session`` at ``out`` (``changes`` edit the layout)."""
    import dataclasses

    return export_session(session, out, dataclasses.replace(STUDY_LAYOUT, **changes))  # type: ignore[arg-type]


def arrays(session: Path) -> SessionArrays:
    """Every stream of a session (images included)."""
    with SessionReader(session) as r:
        return r.read_arrays(images=True)


def metadata(session: Path) -> dict[str, dict[str, str]]:
    """A session's metadata records."""
    with SessionReader(session) as r:
        return dict(r.metadata)


def bag_topics(bag: Path) -> dict[str, str]:
    """Topic → message type of a bag, as ``rosbags`` reads it."""
    with AnyReader([bag]) as r:
        return {c.topic: c.msgtype for c in r.connections}


def bag_messages(bag: Path, topic: str) -> list[tuple[int, object]]:
    """(receive ns, message) of one topic."""
    with AnyReader([bag]) as r:
        conns = [c for c in r.connections if c.topic == topic]
        return [(t, r.deserialize(raw, c.msgtype)) for c, t, raw in r.messages(connections=conns)]


def rewrite_ros2(
    src: Path,
    dst: Path,
    *,
    storage: str = "sqlite3",
    drop: frozenset[str] = frozenset(),
    copy_as: dict[str, str] | None = None,
    rename: dict[str, str] | None = None,
) -> Path:
    """``src`` (any bag) rewritten as a ROS 2 bag: topics in ``drop`` left out, ``copy_as``
    {topic: new topic} (an image topic) also written under the new name, ``rename``
    {topic: new name}."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    plugin = StoragePlugin.SQLITE3 if storage == "sqlite3" else StoragePlugin.MCAP
    copy_as = copy_as or {}
    rename = rename or {}
    with AnyReader([src]) as r, Ros2Writer(dst, version=8, storage_plugin=plugin) as w:
        conns: dict[str, object] = {}

        def put(topic: str, msgtype: str, msg: object, t: int) -> None:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, msgtype, typestore=store)
            w.write(conns[topic], t, store.serialize_cdr(msg, msgtype))  # type: ignore[arg-type]

        for c, t, raw in r.messages():
            if c.topic in drop:
                continue
            msg = r.deserialize(raw, c.msgtype)
            put(rename.get(c.topic, c.topic), c.msgtype, msg, t)
            if c.topic in copy_as:
                data = np.array(msg.data, dtype=np.uint8)  # type: ignore[attr-defined]
                twin = type(msg)(header=msg.header, format=msg.format, data=data)  # type: ignore[attr-defined]
                put(copy_as[c.topic], c.msgtype, twin, t)
    return dst
