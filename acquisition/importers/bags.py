"""Opening bags: ROS 1 ``.bag``, ROS 2 folders (MCAP or sqlite3), and unindexed ``.bag.active``.

``rosbags`` reads indexed bags in a stream (one chunk or one query page at a time). An
unindexed ROS 1 bag goes through ``ros1_active``'s forward scan. Either way a ``BagSource``
hands out ``(topic, receive time ns, message)`` in the bag's order, deserialised.
"""

from __future__ import annotations

import functools
import hashlib
import mmap
import os
import struct
from collections.abc import Callable, Collection, Iterator
from pathlib import Path
from types import TracebackType
from typing import Any, Self

from rosbags.highlevel import AnyReader
from rosbags.interfaces import Connection
from rosbags.typesys import Stores, get_typestore
from ruamel.yaml import YAML
from ruamel.yaml.error import YAMLError

from acquisition.importers import ros1_active, ros1_raw, ros2_raw
from acquisition.importers.conversion import FROM_MESSAGE
from acquisition.importers.errors import NotABagError

ACTIVE_SUFFIX = ".bag.active"


def bag_kind(path: Path) -> str:
    """'ros1', 'ros1-active' or 'ros2'; ``NotABagError`` for anything else."""
    if path.is_dir():
        if (path / "metadata.yaml").is_file():
            return "ros2"
        raise NotABagError(f"{path}: a folder without metadata.yaml is not a ROS 2 bag")
    if not path.is_file():
        raise NotABagError(f"{path}: no such file or folder")
    ros1_active.check_magic(path)
    return "ros1-active" if path.name.endswith(ACTIVE_SUFFIX) else "ros1"


def find_bags(paths: Collection[Path]) -> list[Path]:
    """The bags named, a folder's bags (one level down) for a folder that is not itself a bag."""
    out: list[Path] = []
    for p in paths:
        if p.is_dir() and not (p / "metadata.yaml").is_file():
            inner = sorted(
                c
                for c in p.iterdir()
                if (c.is_dir() and (c / "metadata.yaml").is_file())
                or c.name.endswith((".bag", ACTIVE_SUFFIX))
            )
            if not inner:
                raise NotABagError(f"{p}: a folder with no ROS 1 bags or ROS 2 bag folders in it")
            out.extend(inner)
        else:
            out.append(p)
    return out


def bag_stem(path: Path) -> str:
    """The bag's name without its suffix: ``C_M1_T1_3.bag`` → ``C_M1_T1_3``."""
    name = path.name
    for suffix in (ACTIVE_SUFFIX, ".bag"):
        if name.endswith(suffix):
            return name[: -len(suffix)]
    return name


def bag_files(path: Path) -> list[Path]:
    """The files whose bytes are the bag: the file itself, or a folder's files, sorted."""
    if path.is_dir():
        return sorted(p for p in path.iterdir() if p.is_file())
    return [path]


def sha256_bag(path: Path) -> str:
    """sha256 of the bag's bytes (a folder: its files in name order, each name then its bytes)."""
    h = hashlib.sha256()
    folder = path.is_dir()
    for f in bag_files(path):
        if folder:
            h.update(f.name.encode() + b"\0")
        with open(f, "rb") as fh:
            if os.fstat(fh.fileno()).st_size == 0:
                continue
            with mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as mm:
                h.update(mm)  # one call, outside the GIL, no copy
    return h.hexdigest()


class BagSource:
    """An open bag. Use as a context manager."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self.kind = bag_kind(self.path)
        self.warnings: list[str] = []
        self.custom_data: dict[str, str] = {}
        self._reader: AnyReader | None = None
        self._active: ros1_active.ScanResult | None = None
        self.types: dict[str, str] = {}
        if self.kind == "ros1-active":
            self._open_active()
        else:
            self._open_indexed()

    def _open_indexed(self) -> None:
        try:
            self._reader = AnyReader([self.path])
            self._reader.open()
        except Exception as exc:  # rosbags raises its own errors and KeyError/ValueError
            raise NotABagError(f"{self.path}: cannot be read as a bag ({exc})") from exc
        self.types = {c.topic: c.msgtype for c in self._reader.connections}
        if self.kind == "ros2":
            self.custom_data = _ros2_custom_data(self.path / "metadata.yaml")

    def _open_active(self) -> None:
        # One pass over the connections first (they sit in the chunks): small, chunk by chunk.
        probe = ros1_active.ScanResult()
        for _ in ros1_active.scan(self.path, probe):
            pass
        self._active = probe
        self.types = {c.topic: _normalise_type(c.msgtype) for c in probe.connections.values()}
        self.warnings.append(
            f"{self.path}: an unindexed bag (recording was not closed); imported its "
            f"{probe.chunks} whole chunk(s)"
            + (f", stopped at {probe.stopped}" if probe.stopped else "")
        )

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> None:
        """Idempotent."""
        if self._reader is not None:
            self._reader.close()
            self._reader = None

    def start_time_ns(self) -> int:
        """Receive time of the bag's first message, ns (0 for an empty bag)."""
        if self._reader is not None:
            return int(self._reader.start_time)
        for _c, t, _d in ros1_active.scan(self.path, ros1_active.ScanResult()):
            return t
        return 0

    def messages(self, topics: Collection[str]) -> Iterator[tuple[str, int, Any]]:
        """(topic as written, receive time ns, deserialised message) for ``topics``, bag order."""
        wanted = set(topics)
        if self._reader is not None:
            reader = self._reader
            conns: list[Connection] = [c for c in reader.connections if c.topic in wanted]
            for conn, t, raw in reader.messages(connections=conns):
                yield conn.topic, t, reader.deserialize(raw, conn.msgtype)
            return
        deser = _ros1_store().deserialize_ros1  # standard types only
        for c, t, raw in ros1_active.scan(self.path, ros1_active.ScanResult()):
            if c.topic in wanted:
                yield c.topic, t, deser(raw, _normalise_type(c.msgtype))

    def decoded(self, topics: Collection[str]) -> Iterator[tuple[str, int, Any]]:
        """(topic as written, receive time ns, plain values) for ``topics``, bag order: the
        values ``conversion.FROM_MESSAGE`` gives for the topic's type. ROS 1 messages of the
        standard definitions and little-endian ROS 2 messages are decoded from their bytes
        (``ros1_raw``, ``ros2_raw``), the rest deserialised by ``rosbags``.
        Raises ``WrongTypeError`` for a message that does not decode."""
        wanted = set(topics)
        if self._reader is not None:
            reader = self._reader
            conns: list[Connection] = [c for c in reader.connections if c.topic in wanted]
            if self.kind == "ros1" and len(reader.readers) == 1:
                fast = [ros1_raw.DECODERS.get(c.msgtype) if _standard(c) else None for c in conns]
                for rank, t, raw in ros1_raw.indexed_messages(reader.readers[0], conns):
                    conn = conns[rank]
                    values = _values(
                        self.path, conn.topic, conn.msgtype, raw, fast[rank], reader.deserialize
                    )
                    yield conn.topic, t, values
                return
            cdr = (
                {c.id: ros2_raw.DECODERS.get(c.msgtype) for c in conns}
                if self.kind == "ros2"
                else {}
            )
            for conn, t, raw in reader.messages(connections=conns):
                decode = cdr.get(conn.id)
                if decode is not None and not ros2_raw.little_endian(raw):
                    decode = None  # big-endian CDR: rosbags reads it
                values = _values(
                    self.path, conn.topic, conn.msgtype, raw, decode, reader.deserialize
                )
                yield conn.topic, t, values
            return
        for c, t, raw in ros1_active.scan(self.path, ros1_active.ScanResult()):
            if c.topic not in wanted:
                continue
            msgtype = _normalise_type(c.msgtype)
            decode = ros1_raw.DECODERS[msgtype] if ros1_raw.MD5.get(msgtype) == c.md5sum else None
            values = _values(
                self.path, c.topic, msgtype, raw, decode, _ros1_store().deserialize_ros1
            )
            yield c.topic, t, values

    def first(self, topic: str) -> Any | None:
        """The first message of ``topic`` (or ``None``)."""
        for _t, _ns, msg in self.messages([topic]):
            return msg
        return None


def _values(
    path: Path,
    topic: str,
    msgtype: str,
    raw: Any,
    decode: Callable[[Any], Any] | None,
    deserialize: Callable[[Any, str], Any],
) -> Any:
    """One message's values: by ``decode`` (a raw decoder of ``ros1_raw`` or ``ros2_raw``)
    when given, else deserialised by ``rosbags`` and converted. A message its raw decoder
    cannot read is a one-line error naming the bag and the topic."""
    if decode is None:
        return FROM_MESSAGE[msgtype](deserialize(bytes(raw), msgtype))
    try:
        return decode(raw)
    except (struct.error, UnicodeDecodeError) as exc:
        raise ros1_raw.decode_error(f"{path}: topic {topic}", msgtype, exc) from exc


def _standard(conn: Connection) -> bool:
    """Whether ``conn`` carries one of ``ros1_raw``'s types with its standard definition."""
    return ros1_raw.MD5.get(conn.msgtype) == conn.digest


@functools.cache
def _ros1_store() -> Any:
    return get_typestore(Stores.ROS1_NOETIC)


def _normalise_type(msgtype: str) -> str:
    """ROS 1 ``pkg/Type`` → ``pkg/msg/Type`` (the name ``rosbags`` uses for both generations)."""
    parts = msgtype.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else msgtype


def _ros2_custom_data(path: Path) -> dict[str, str]:
    """``custom_data`` of a ROS 2 bag's ``metadata.yaml`` (empty when it has none)."""
    try:
        meta = YAML(typ="safe").load(path.read_text())
    except (OSError, YAMLError):
        return {}
    info = meta.get("rosbag2_bagfile_information", {}) if isinstance(meta, dict) else {}
    data = info.get("custom_data") if isinstance(info, dict) else None
    return {str(k): str(v) for k, v in data.items()} if isinstance(data, dict) else {}
