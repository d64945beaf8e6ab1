"""Which bag topic plays which role: the ``study`` (dVRK 1.x) and ``crtk`` (dVRK 2.x) profiles.

A *role* is what the importer needs from a bag (the force sensor, each PSM stream, the
cameras). A profile lists, per role, the topic names the rigs of that generation use (``{arm}``
stands for ``PSM1``/``PSM2``/``PSM3``); ``--map ROLE=TOPIC`` overrides any of them. Topic names
are compared with a leading slash (the study's bags sometimes omit it).
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from acquisition.importers.errors import MissingRoleError, ProfileError, WrongTypeError

WRENCH = "geometry_msgs/msg/WrenchStamped"
POSE = "geometry_msgs/msg/PoseStamped"
TWIST = "geometry_msgs/msg/TwistStamped"
JOINTS = "sensor_msgs/msg/JointState"
MATRIX = "std_msgs/msg/Float64MultiArray"
IMAGE = "sensor_msgs/msg/CompressedImage"


@dataclass(frozen=True)
class Role:
    """One thing the importer reads: its name, the message type it needs, whether required."""

    name: str
    msgtype: str
    required: bool
    help: str


ROLES: tuple[Role, ...] = (
    Role("force", WRENCH, True, "force sensor wrench (sensor frame)"),
    Role("measured_js", JOINTS, True, "measured joint state, 6 joints"),
    Role("setpoint_js", JOINTS, True, "desired joint state, 6 joints"),
    Role("jaw_measured_js", JOINTS, True, "measured jaw state"),
    Role("jaw_setpoint_js", JOINTS, True, "desired jaw state"),
    Role("measured_cp", POSE, True, "tool-tip pose, PSM base frame"),
    Role("body_twist", TWIST, False, "tool-tip twist, body frame (taken as is)"),
    Role("base_twist", TWIST, False, "tool-tip twist, base-oriented (rotated into the body)"),
    Role("wrench", WRENCH, True, "the dVRK's wrench estimate, body frame"),
    Role("jacobian", MATRIX, False, "body Jacobian 6x6, row-major (else computed)"),
    Role("camera", IMAGE, True, "left camera, compressed"),
    Role("camera_right", IMAGE, False, "right camera, compressed (kept as its own topic)"),
)
ROLE_BY_NAME: dict[str, Role] = {r.name: r for r in ROLES}

ARMS: tuple[str, ...] = ("PSM1", "PSM2", "PSM3")


@dataclass(frozen=True)
class Profile:
    """A generation's topic names per role; ``arm_pattern`` finds the arms a bag holds."""

    name: str
    arm_pattern: str
    candidates: Mapping[str, tuple[str, ...]]


PROFILES: dict[str, Profile] = {
    "study": Profile(
        "study",
        r"^/dvrk/(PSM[123])/",
        {
            "force": ("/force_sensor", "/netft_data"),
            "measured_js": ("/dvrk/{arm}/state_joint_current",),
            "setpoint_js": ("/dvrk/{arm}/state_joint_desired",),
            "jaw_measured_js": ("/dvrk/{arm}/state_jaw_current",),
            "jaw_setpoint_js": ("/dvrk/{arm}/state_jaw_desired",),
            "measured_cp": ("/dvrk/{arm}/position_cartesian_current",),
            "base_twist": ("/dvrk/{arm}/twist_body_current",),
            "wrench": ("/dvrk/{arm}/wrench_body_current",),
            "jacobian": ("/dvrk/{arm}/jacobian_body",),
            "camera": ("/camera/left/image_color/compressed", "/camera/left/image_raw/compressed"),
            "camera_right": (
                "/camera/right/image_color/compressed",
                "/camera/right/image_raw/compressed",
            ),
        },
    ),
    "crtk": Profile(
        "crtk",
        r"^/(PSM[123])/measured_js$",
        {
            "force": ("/force_torque_sensor_broadcaster/wrench", "/netft_data"),
            "measured_js": ("/{arm}/measured_js",),
            "setpoint_js": ("/{arm}/setpoint_js",),
            "jaw_measured_js": ("/{arm}/jaw/measured_js",),
            "jaw_setpoint_js": ("/{arm}/jaw/setpoint_js",),
            "measured_cp": ("/{arm}/measured_cp",),
            "body_twist": ("/{arm}/local/measured_cv",),
            "base_twist": ("/{arm}/measured_cv",),
            "wrench": ("/{arm}/body/measured_cf",),
            "jacobian": ("/{arm}/body/jacobian",),
            "camera": (
                "/camera/left/image_color/compressed",
                "/camera/left/image_raw/compressed",
                "/camera/left/compressed",
            ),
            "camera_right": (
                "/camera/right/image_color/compressed",
                "/camera/right/image_raw/compressed",
                "/camera/right/compressed",
            ),
        },
    ),
}
PROFILE_NAMES: tuple[str, ...] = ("auto", *PROFILES)


def normalise(topic: str) -> str:
    """A topic name with exactly one leading slash."""
    return "/" + topic.lstrip("/")


def parse_maps(items: Sequence[str]) -> dict[str, str]:
    """``ROLE=TOPIC`` options → {role: normalised topic}; unknown roles are refused."""
    out: dict[str, str] = {}
    for item in items:
        role, sep, topic = item.partition("=")
        role = role.strip()
        if not sep or not topic.strip():
            raise ProfileError(f"--map {item!r}: expected ROLE=TOPIC")
        if role not in ROLE_BY_NAME:
            raise ProfileError(
                f"--map {item!r}: unknown role {role!r}; roles: {', '.join(ROLE_BY_NAME)}"
            )
        out[role] = normalise(topic.strip())
    return out


@dataclass(frozen=True)
class Resolution:
    """The outcome: profile and arm used, and the bag's own topic name per role."""

    profile: str
    arm: str
    topics: dict[str, str]
    auto: bool


def describe_topics(types: Mapping[str, str]) -> str:
    """``/a (type), /b (type)`` for error messages."""
    return ", ".join(f"{t} ({m})" for t, m in sorted(types.items())) or "no topics"


def _arms(profile: Profile, normalised: Sequence[str]) -> list[str]:
    pattern = re.compile(profile.arm_pattern)
    return sorted({m.group(1) for t in normalised if (m := pattern.match(t))})


def resolve(
    bag: str,
    types: Mapping[str, str],
    *,
    profile: str = "auto",
    arm: str | None = None,
    maps: Mapping[str, str] | None = None,
) -> Resolution:
    """Choose each role's topic in a bag whose topics (as written) have message ``types``.

    Raises ``ProfileError`` (unknown profile or arm, several arms), ``MissingRoleError`` (naming
    the role and listing the bag's topics and types) or ``WrongTypeError``.
    """
    maps = dict(maps or {})
    by_norm = {normalise(t): t for t in types}
    if profile not in PROFILE_NAMES:
        raise ProfileError(
            f"unknown profile {profile!r}; expected one of {', '.join(PROFILE_NAMES)}"
        )
    if arm is not None and arm not in ARMS:
        raise ProfileError(f"unknown arm {arm!r}; expected one of {', '.join(ARMS)}")
    auto = profile == "auto"
    if auto:
        found = [p for p in PROFILES.values() if _arms(p, list(by_norm))]
        if not found:
            if not maps:
                raise ProfileError(
                    f"{bag}: cannot tell the profile (no /dvrk/PSMn/ or /PSMn/measured_js topic); "
                    f"give --profile or --map; the bag has: {describe_topics(types)}"
                )
            found = [PROFILES["crtk"]]
        chosen = found[0]
    else:
        chosen = PROFILES[profile]
    arms = _arms(chosen, list(by_norm))
    if arm is None:
        if len(arms) > 1:
            raise ProfileError(f"{bag}: several arms ({', '.join(arms)}); choose one with --arm")
        arm = arms[0] if arms else "PSM1"
    topics: dict[str, str] = {}
    for role in ROLES:
        if role.name in maps:
            wanted = maps[role.name]
            if wanted not in by_norm:
                raise MissingRoleError(
                    f"{bag}: --map {role.name}={wanted}: no such topic; "
                    f"the bag has: {describe_topics(types)}"
                )
            topics[role.name] = by_norm[wanted]
            continue
        for pattern in chosen.candidates.get(role.name, ()):
            name = pattern.format(arm=arm)
            if name in by_norm:
                topics[role.name] = by_norm[name]
                break
    if "body_twist" in topics:
        topics.pop("base_twist", None)  # the body twist is taken as is when the bag has it
    for role in ROLES:
        if role.required and role.name not in topics:
            raise MissingRoleError(
                f"{bag}: no topic for role {role.name!r} ({role.help}) with profile "
                f"{chosen.name}, arm {arm}; give --map {role.name}=TOPIC; "
                f"the bag has: {describe_topics(types)}"
            )
    if "body_twist" not in topics and "base_twist" not in topics:
        raise MissingRoleError(
            f"{bag}: no topic for role 'body_twist' or 'base_twist' (tool-tip twist) with profile "
            f"{chosen.name}, arm {arm}; give --map body_twist=TOPIC or --map base_twist=TOPIC; "
            f"the bag has: {describe_topics(types)}"
        )
    for name, topic in topics.items():
        want = ROLE_BY_NAME[name].msgtype
        if types[topic] != want:
            raise WrongTypeError(
                f"{bag}: topic {topic} (role {name}) has type {types[topic]}; expected {want}"
            )
    return Resolution(profile=chosen.name, arm=arm, topics=topics, auto=auto)
