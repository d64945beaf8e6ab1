"""``acq import rosbag``: one bag in, one session file out, in a stream.

Memory stays bounded whatever the bag's length (but for the bag's index, which ``rosbags``
holds anyway): messages go from the bag's reader straight to the session writer (a camera
frame by reference to the mapped bag, until its chunk is written); the only buffers are a few
recent poses (to rotate base-oriented twists with the pose of the same instant) and the
twists waiting for that pose.
"""

from __future__ import annotations

import json
import re
from collections import Counter, deque
from collections.abc import Callable, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from acquisition.importers import conversion as cv
from acquisition.importers.bags import BagSource, bag_stem, find_bags, sha256_bag
from acquisition.importers.errors import BagImportError, MissingRoleError, WrongTypeError
from acquisition.importers.profiles import Resolution, resolve
from acquisition.importers.session_io import (
    SessionSink,
    session_out,
    software_version,
)
from schemas import topics as tp
from schemas.conditions import ClipName
from schemas.session import DeviceInfo, RigGeometry, SessionInfo
from sessions.errors import SessionExistsError

#: ``custom_data`` key of a ROS 2 bag exported by forcekit: the original session info (JSON).
SESSION_CUSTOM_DATA = "forcekit.session"
#: Chunk compression of imported sessions: none, since their bulk is the bag's JPEG or PNG
#: frames, which zstd cannot shrink (it only costs ~2 ns a byte to find that out); the JSON
#: streams are ~2 % of the bytes.
SESSION_COMPRESSION = "none"
#: Most twists waiting for the pose of their instant before the nearest pose is used.
MAX_PENDING_TWISTS = 32
#: Recent poses kept to find the one of a twist's instant.
POSE_RING = 16

_CLIP_RE = re.compile(r"^(L[123]|R[123]|Z[123]|C)_(M[12])_(T[12])_(\d+)")

#: Session topic of each role that maps one-to-one.
_DIRECT: dict[str, str] = {
    "measured_js": tp.PSM_MEASURED_JS,
    "setpoint_js": tp.PSM_SETPOINT_JS,
    "jaw_measured_js": tp.JAW_MEASURED_JS,
    "jaw_setpoint_js": tp.JAW_SETPOINT_JS,
}


@dataclass(frozen=True)
class ImportOptions:
    """What the command line chose; ``clip`` overrides the name taken from the bag."""

    profile: str = "auto"
    maps: dict[str, str] = field(default_factory=dict)
    arm: str | None = None
    clip: str | None = None


@dataclass(frozen=True)
class ImportResult:
    """One imported bag."""

    source: Path
    session: Path
    clip: str
    profile: str
    auto: bool
    arm: str
    topics: dict[str, str]
    messages: int
    bag_seconds: float
    warnings: list[str]


def clip_from_name(name: str) -> ClipName:
    """``C_M1_T1_3`` or ``C_M1_T1_03`` (anything after the index ignored) → ``C_M1_T1_03``."""
    m = _CLIP_RE.match(name)
    if m is None:
        raise BagImportError(
            f"{name!r}: cannot read a clip name (CONFIG_MATERIAL_TOOL_INDEX, e.g. C_M1_T1_3); "
            "give --clip"
        )
    return ClipName.parse(f"{m.group(1)}_{m.group(2)}_{m.group(3)}_{int(m.group(4)):02d}")


def _image_size(data: bytes | memoryview, where: str) -> tuple[int, int]:
    img = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise WrongTypeError(f"{where}: the first frame does not decode")
    return int(img.shape[1]), int(img.shape[0])


def _session_info(
    src: BagSource, res: Resolution, options: ImportOptions, size: tuple[int, int]
) -> SessionInfo:
    if SESSION_CUSTOM_DATA in src.custom_data:
        try:
            info = SessionInfo.model_validate_json(src.custom_data[SESSION_CUSTOM_DATA])
        except ValueError as exc:
            raise BagImportError(
                f"{src.path}: custom_data {SESSION_CUSTOM_DATA} is not a session info ({exc})"
            ) from exc
        if options.clip is not None:
            info = info.model_copy(update={"clip": clip_from_name(options.clip)})
        return info
    clip = clip_from_name(options.clip or bag_stem(src.path))
    generation = "dVRK 1.x (ROS 1 names)" if res.profile == "study" else "dVRK 2.x (CRTK names)"
    force_topic = res.topics["force"]
    return SessionInfo(
        clip=clip,
        notes=f"imported from {src.path.name} (profile {res.profile}, arm {res.arm})",
        start_time_ns=max(0, src.start_time_ns()),
        rig=RigGeometry.placeholder(*size),
        devices={
            "force_sensor": DeviceInfo(
                driver="rosbag", address=force_topic, model=src.types[force_topic]
            ),
            "psm": DeviceInfo(driver="rosbag", address=res.arm, model=generation),
            "camera": DeviceInfo(
                driver="rosbag", address=res.topics["camera"], model=f"{size[0]}x{size[1]}"
            ),
        },
        software_version=software_version(),
    )


class _Streams:
    """Converts each role's messages and writes them; holds the twist/pose pairing."""

    def __init__(self, writer: SessionSink, res: Resolution, info: SessionInfo, where: str):
        self.w = writer
        self.res = res
        self.where = where
        self.kin = cv.kinematics_for(info.clip.tool) if "jacobian" not in res.topics else None
        self.poses: deque[tuple[float, cv.Rotation]] = deque(maxlen=POSE_RING)
        self.pending: deque[tuple[float, int, float | None, Any, Any]] = deque()
        self.frames: Counter[str] = Counter()
        self.sizes: dict[str, tuple[int, int]] = {}
        self.counts: Counter[str] = Counter()
        self.no_clock: Counter[str] = Counter()
        self.first_ns: int | None = None
        self.last_ns = 0
        self._where: dict[str, str] = {}

    def _clock(self, role: str, stamp: float | None) -> float | None:
        if stamp is None:
            self.no_clock[role] += 1
        return stamp

    def handle(self, role: str, t_ns: int, v: Any) -> None:
        """Write one message of ``role`` received at ``t_ns``; ``v`` holds its values as
        ``conversion.FROM_MESSAGE`` gives them for the role's type."""
        self.counts[role] += 1
        if self.first_ns is None:
            self.first_ns = t_ns
        self.last_ns = max(self.last_ns, t_ns)
        where = self._where.get(role)
        if where is None:
            where = self._where[role] = f"{self.where}: topic {self.res.topics[role]}"
        if role == "force":
            stamp, values = v
            self._clock(role, stamp)
            self.w.write_json(tp.FORCE, cv.wrench_json(stamp, values, "sensor", where), t_ns)
        elif role in _DIRECT:
            stamp, pos, vel, eff = v
            self._clock(role, stamp)
            data = cv.joints_json(stamp, pos, vel, eff, cv.JOINT_NAMES[role], where)
            self.w.write_json(_DIRECT[role], data, t_ns)
            if role == "measured_js" and self.kin is not None:
                q = [float(x) for x in pos[:6]]
                data = cv.computed_jacobian_json(self.kin, q, stamp)
                self.w.write_json(tp.PSM_JACOBIAN, data, t_ns)
        elif role == "measured_cp":
            stamp, pos, quat, frame = v
            dt = self._clock(role, stamp)
            self.w.write_json(
                tp.PSM_MEASURED_CP, cv.pose_json(stamp, pos, quat, frame, where), t_ns
            )
            instant = dt if dt is not None else t_ns * 1e-9
            self.poses.append((instant, cv.quat_rotation(quat)))
            self._resolve(instant)
        elif role == "body_twist":
            stamp, lin, ang = v
            data = cv.twist_json(self._clock(role, stamp), lin, ang, where=where)
            self.w.write_json(tp.PSM_MEASURED_CV, data, t_ns)
        elif role == "base_twist":
            stamp, lin, ang = v
            dt = self._clock(role, stamp)
            instant = dt if dt is not None else t_ns * 1e-9
            self.pending.append((instant, t_ns, dt, lin, ang))
            latest = self.poses[-1][0] if self.poses else -np.inf
            self._resolve(latest)
        elif role == "wrench":
            stamp, values = v
            self._clock(role, stamp)
            self.w.write_json(
                tp.PSM_MEASURED_CF, cv.wrench_json(stamp, values, "body", where), t_ns
            )
        elif role == "jacobian":
            self.w.write_json(tp.PSM_JACOBIAN, cv.jacobian_json(v, where), t_ns)
        elif role in ("camera", "camera_right"):
            self._frame(role, t_ns, v, where)

    def _frame(self, role: str, t_ns: int, v: Any, where: str) -> None:
        image_topic, info_topic, frame_id = (
            (tp.CAMERA_IMAGE, tp.CAMERA_FRAME_INFO, "camera_left")
            if role == "camera"
            else (tp.CAMERA_RIGHT_IMAGE, tp.CAMERA_RIGHT_FRAME_INFO, "camera_right")
        )
        stamp, declared, raw = v
        # Kept as it is (no re-encoding); a read-only view of the bag is written from there.
        data = raw if isinstance(raw, memoryview) and raw.readonly else bytes(raw)
        fmt = cv.image_format(data, declared, where)
        if role not in self.sizes:
            self.sizes[role] = _image_size(data, where)
        index = self.frames[role]
        self.frames[role] += 1
        dt = self._clock(role, stamp)
        self.w.write_image(image_topic, data, fmt, t_ns, frame_id=frame_id, sequence=index)
        info = cv.frame_info_json(index, dt, self.sizes[role], fmt)
        self.w.write_json(info_topic, info, t_ns, sequence=index)

    def _resolve(self, up_to: float, *, force: bool = False) -> None:
        """Convert waiting twists whose instant's pose has arrived (all of them if ``force``)."""
        while self.pending and (
            force or self.pending[0][0] <= up_to or len(self.pending) > MAX_PENDING_TWISTS
        ):
            instant, t_ns, dt, lin, ang = self.pending.popleft()
            if not self.poses:
                raise MissingRoleError(
                    f"{self.where}: a base-oriented twist before any pose on "
                    f"{self.res.topics['measured_cp']}; cannot rotate it into the body frame"
                )
            rot = min(self.poses, key=lambda p: abs(p[0] - instant))[1]
            data = cv.twist_json(dt, lin, ang, rot, self._where.get("base_twist", self.where))
            self.w.write_json(tp.PSM_MEASURED_CV, data, t_ns)

    def finish(self) -> None:
        """Flush the twists still waiting."""
        self._resolve(np.inf, force=True)


def import_bag(path: Path, out_dir: Path, options: ImportOptions | None = None) -> ImportResult:
    """Import one bag into ``out_dir/CLIP.mcap``; on any error nothing is left in ``out_dir``."""
    options = options or ImportOptions()
    path = Path(path)
    with BagSource(path) as src:
        res = resolve(
            str(path), src.types, profile=options.profile, arm=options.arm, maps=options.maps
        )
        first = src.first(res.topics["camera"])
        if first is None:
            raise MissingRoleError(
                f"{path}: topic {res.topics['camera']} (role camera) has no frames"
            )
        where = f"{path}: topic {res.topics['camera']}"
        cv.image_format(bytes(first.data), str(first.format), where)
        size = _image_size(bytes(first.data), where)
        info = _session_info(src, res, options, size)
        out = Path(out_dir) / f"{info.clip.name}.mcap"
        if out.exists():
            raise SessionExistsError(f"{out}: a session file is already there; not overwriting")
        by_topic: dict[str, list[str]] = {}
        for role, topic in res.topics.items():
            by_topic.setdefault(topic, []).append(role)
        # The session is built here, in the reading thread (a second process cost more in
        # sending the camera frames through a pipe than it saved); its chunks' CRCs and writes,
        # and the bag's hash, run on threads beside it (zlib, hashlib and file writes work
        # outside the GIL).
        with session_out(out, info, compression=SESSION_COMPRESSION, background_writes=True) as w:
            hasher = ThreadPoolExecutor(max_workers=1)
            try:
                sha_future = hasher.submit(sha256_bag, path)
                streams = _Streams(w, res, info, str(path))
                streams.sizes["camera"] = size  # of the first frame: decoded once
                for topic, t_ns, msg in src.decoded(by_topic):
                    try:
                        for role in by_topic[topic]:
                            streams.handle(role, t_ns, msg)
                    except AttributeError as exc:
                        raise WrongTypeError(
                            f"{path}: topic {topic}: a message without the fields of its role "
                            f"({exc})"
                        ) from exc
                streams.finish()
                for role in ("force", "measured_js", "measured_cp", "camera"):
                    if streams.counts[role] == 0:
                        raise MissingRoleError(
                            f"{path}: topic {res.topics[role]} (role {role}) is empty"
                        )
                w.add_metadata(
                    tp.IMPORT_METADATA,
                    _import_record(src, res, streams, sha_future.result()),
                )
            finally:
                hasher.shutdown(wait=True)
    span_ns = streams.last_ns - (streams.first_ns or 0)
    return ImportResult(
        source=path,
        session=out,
        clip=info.clip.name,
        profile=res.profile,
        auto=res.auto,
        arm=res.arm,
        topics=dict(res.topics),
        messages=sum(streams.counts.values()),
        bag_seconds=span_ns / 1e9 if streams.first_ns is not None else 0.0,
        warnings=list(src.warnings),
    )


def _import_record(
    src: BagSource, res: Resolution, streams: _Streams, sha256: str
) -> dict[str, str]:
    """The ``import`` metadata record: where the session came from and how it was read."""
    return {
        "source_path": str(src.path.resolve()),
        "source_sha256": sha256,
        "source_kind": src.kind,
        "profile": res.profile,
        "profile_chosen": "auto" if res.auto else "given",
        "arm": res.arm,
        "mapping": json.dumps(res.topics, sort_keys=True),
        "jacobian": (
            f"from {res.topics['jacobian']}"
            if "jacobian" in res.topics
            else "computed from measured joints (tool kinematic model)"
        ),
        "twist": (
            f"body twist from {res.topics['body_twist']}, as is"
            if "body_twist" in res.topics
            else f"{res.topics['base_twist']} rotated into the body frame by the pose"
        ),
        "messages": json.dumps(dict(streams.counts), sort_keys=True),
        "without_device_clock": json.dumps(dict(streams.no_clock), sort_keys=True),
        "warnings": json.dumps(src.warnings),
    }


def import_bags(
    paths: Sequence[Path],
    out_dir: Path,
    options: ImportOptions | None = None,
    *,
    workers: int = 1,
    on_done: Callable[[ImportResult], None] | None = None,
    executor: Executor | None = None,
) -> list[ImportResult]:
    """Import every bag of ``paths`` (bags, or folders of bags), one task per bag: on
    ``executor`` when given (a Ray executor, say: tasks get paths, so the bags and ``out_dir``
    must be on a filesystem every worker sees), else a local process pool of ``workers`` when
    that is more than one. Two bags named for the same clip are refused before anything is
    written."""
    options = options or ImportOptions()
    bags = find_bags(paths)
    if options.clip is not None and len(bags) > 1:
        raise BagImportError(
            f"--clip {options.clip} names one clip but {len(bags)} bags were given"
        )
    _check_clashes(bags)
    results: list[ImportResult] = []
    if executor is not None:
        return _run_on(executor, bags, out_dir, options, on_done)
    if workers <= 1 or len(bags) <= 1:
        for bag in bags:
            r = import_bag(bag, out_dir, options)
            results.append(r)
            if on_done is not None:
                on_done(r)
        return results
    with ProcessPoolExecutor(max_workers=workers) as pool:
        return _run_on(pool, bags, out_dir, options, on_done)


def _run_on(
    pool: Executor,
    bags: Sequence[Path],
    out_dir: Path,
    options: ImportOptions,
    on_done: Callable[[ImportResult], None] | None,
) -> list[ImportResult]:
    results: list[ImportResult] = []
    futures = [pool.submit(import_bag, bag, out_dir, options) for bag in bags]
    for fut in futures:
        r = fut.result()
        results.append(r)
        if on_done is not None:
            on_done(r)
    return results


def _check_clashes(bags: Sequence[Path]) -> None:
    seen: dict[str, Path] = {}
    for bag in bags:
        try:
            name = clip_from_name(bag_stem(bag)).name
        except BagImportError:
            continue  # reported when that bag is imported
        if name in seen:
            raise BagImportError(f"{seen[name]} and {bag} are both clip {name}; import them apart")
        seen[name] = bag
